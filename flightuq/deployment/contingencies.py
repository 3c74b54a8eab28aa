"""Contingencies: what flies while the monitor does not trust the policy. Pluggable by name.

- `descend-uncertainty` (the paper's "safe" model): turn toward the steepest descent of the watched
  uncertainty with respect to position, the field averaged over headings as the paper's heatmap is.
  The gradient is a central difference over a short geodesic step (north/south/east/west of the aircraft,
  `step_m`), each point observed at H headings: 4 x H observations in ONE batched forward, no backward pass.
  Central differences rather than autograd because (a) they reuse the numpy observation function exactly,
  where autograd would need the geodesy rewritten in torch, (b) they work for any uncertainty source (a
  synthetic field in tests has no autograd), and (c) they cost one forward, where autograd needs a forward
  and a backward pass and the observation's Jacobian besides: 2.3x the time in `tools/bench_monitor.py`,
  which also finds the two directions a median 1.2 deg apart. The step, 1 km, is one decision's flight.
- `confident-action` (Hoel et al.'s Ensemble Quantile Networks rule, which the paper does not try): among
  K evenly spaced heading changes, the one with the best risk value (mean over members of CVaR_alpha, the
  actor's own objective) whose own score is under the release threshold; when none is, `descend-uncertainty`.
- `baseline` (the detector-avoiding heuristic) and `hold-heading`.

A user's contingency is any `Controller`: pass it to `SwitchingController`, or `register_contingency(name,
factory)` so `flightuq deploy --contingency name` finds it (docs/deployment.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightuq.callables import PolicyUncertainty
from flightuq.channels import scores
from flightuq.controllers.base import Controller, HoldHeading
from flightuq.controllers.baseline import BaselineController
from flightuq.deployment.monitor import Monitor
from flightuq.deployment.normalisation import Normaliser
from flightuq.deployment.position import Locator
from flightuq.episodes.fields import heading_angles, observe_at_headings
from flightuq.errors import ConfigError
from flightuq.geodesy import forward, wrap_deg
from flightuq.scenario import Scenario
from flightuq.task.observation import Observer

# obs (n, size), env actions (n, 1) -> (risk value, u_e, u_a), each (n,), at those (s, a).
CandidateSource = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]

_COMPASS = np.array([0.0, 180.0, 90.0, -90.0])  # north, south, east, west of the aircraft


@dataclass
class ContingencyContext:
    """What a contingency factory may use: the monitor's scenario, source, scale and state."""

    scenario: Scenario
    source: PolicyUncertainty
    normaliser: Normaliser
    monitor: Monitor
    candidates: CandidateSource | None = None


class DescendUncertainty:
    """Turn (within the scenario's per-decision limit) down the heading-averaged watched uncertainty."""

    name = "descend-uncertainty"
    batchable = False

    def __init__(
        self,
        scenario: Scenario,
        source: PolicyUncertainty,
        normaliser: Normaliser,
        channel: str,
        *,
        headings: int = 8,
        step_m: float = 1000.0,
    ) -> None:
        self.locate = Locator(scenario)
        self.observer = Observer(scenario)
        self.source, self.normaliser, self.channel = source, normaliser, channel
        self.step_m = step_m
        self.max_change = scenario.action.max_heading_change_deg
        self.headings = heading_angles(headings)
        self.gradient = (math.nan, math.nan)  # last d(u)/d(north, east) per metre, for telemetry and tests
        self.last_channel = channel if channel != "both" else "epistemic"  # the channel last descended
        self._at = (math.nan, math.nan, math.nan)  # (lat, lon, heading) of the last `query_rows`

    def reset(self, seed: int | None = None) -> None:
        self.gradient = (math.nan, math.nan)

    def decided_by(self) -> str:
        return self.name

    def query_rows(self, obs: np.ndarray) -> np.ndarray | None:
        """The 4 x H observations around the aircraft whose (u_e, u_a) `act_from` needs (the monitor
        scores them in its own batch while this contingency flies: one forward for both)."""
        self._at = self.locate(obs)
        return self.rows_around(*self._at[:2])

    def act_from(self, obs: np.ndarray, u_e: np.ndarray, u_a: np.ndarray) -> np.ndarray:
        """The action at `obs` given the source's values on `query_rows(obs)`."""
        _, _, heading = self._at
        target = self._descent(u_e, u_a)
        return self.turn_toward(np.array([heading]), np.array([math.nan if target is None else target]))[0]

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_from(obs, *self.source(self.query_rows(obs)))

    def rows_around(self, lat: float, lon: float) -> np.ndarray:
        """Observations at `step_m` north, south, east and west of (lat, lon), each at the H headings (the
        geodesics measured once per point)."""
        return self.rows_around_many(np.array([lat], np.float64), np.array([lon], np.float64))

    def descent_azimuth(self, lat: float, lon: float) -> float | None:
        """Azimuth (deg) of steepest descent at (lat, lon), or None where the field is flat there."""
        return self._descent(*self.source(self.rows_around(lat, lon)))

    # The same steps for n aircraft at once: one aircraft alone goes through exactly these array operations
    # (n = 1), so a batched monitor and the single-episode loop compute the same bits.

    def rows_around_many(self, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        """(n x 4 x H, obs) rows: aircraft-major, then north/south/east/west, then heading."""
        n = len(_COMPASS) * len(lat)
        plat, plon, _ = forward(
            np.repeat(lat, len(_COMPASS)),
            np.repeat(lon, len(_COMPASS)),
            np.tile(_COMPASS, len(lat)),
            np.full(n, self.step_m),
        )
        return observe_at_headings(self.observer, self.observer.geometry.measure(plat, plon), self.headings)

    def descent_many(self, u_e: np.ndarray, u_a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(azimuth of steepest descent, NaN where flat; d(u)/d(north); d(u)/d(east)), each (n,), from the
        source's values on `rows_around_many`."""
        shape = (-1, len(_COMPASS), len(self.headings))
        u_e, u_a = (np.asarray(u, dtype=np.float64).reshape(shape).mean(axis=2) for u in (u_e, u_a))
        u = np.where(self._descends_epistemic(u_e.mean(axis=1), u_a.mean(axis=1))[:, None], u_e, u_a)
        g_north, g_east = (u[:, 0] - u[:, 1]) / (2 * self.step_m), (u[:, 2] - u[:, 3]) / (2 * self.step_m)
        flat = ((g_north == 0) & (g_east == 0)) | ~np.isfinite(g_north + g_east)
        target = np.full(len(u), math.nan)
        target[~flat] = np.degrees(np.arctan2(-g_east[~flat], -g_north[~flat]))
        return target, g_north, g_east

    def turn_toward(self, heading: np.ndarray, target: np.ndarray) -> np.ndarray:
        """(n, 1) actions turning from `heading` toward `target` (NaN: straight on) within the limit."""
        change = np.zeros(len(heading))
        aim = ~np.isnan(target)
        change[aim] = wrap_deg(target[aim] - heading[aim])
        return np.clip(change / self.max_change, -1.0, 1.0).astype(np.float32)[:, None]

    def _descent(self, u_e: np.ndarray, u_a: np.ndarray) -> float | None:
        target, g_north, g_east = self.descent_many(u_e, u_a)
        self.gradient = (float(g_north[0]), float(g_east[0]))
        return None if math.isnan(target[0]) else float(target[0])

    def _descends_epistemic(self, u_e: np.ndarray, u_a: np.ndarray) -> np.ndarray:
        if self.channel != "both":
            epistemic = np.full(len(u_e), self.channel == "epistemic")
        else:
            s_e, s_a = self.normaliser.score(u_e, u_a)
            epistemic = np.asarray(s_e >= s_a)
        self.last_channel = "epistemic" if epistemic[-1] else "aleatoric"
        return epistemic


class ConfidentAction:
    """Best risk value among K heading changes whose own score is under the release threshold."""

    name = "confident-action"
    batchable = False

    def __init__(
        self,
        candidates: CandidateSource,
        normaliser: Normaliser,
        monitor: Monitor,
        fallback: DescendUncertainty,
        *,
        k: int = 9,
    ) -> None:
        self.candidates, self.normaliser, self.monitor = candidates, normaliser, monitor
        self.fallback = fallback
        self.actions = np.linspace(-1.0, 1.0, k, dtype=np.float32)[:, None]
        self._decided = self.name
        self.allowed = 0  # candidates under the threshold at the last decision

    def reset(self, seed: int | None = None) -> None:
        self.fallback.reset(seed)
        self._decided = self.name

    def decided_by(self) -> str:
        return self._decided

    def query_rows(self, obs: np.ndarray) -> np.ndarray | None:
        """While the fallback flies (it likely will again), its rows, scored in the monitor's batch."""
        return self.fallback.query_rows(obs) if self._decided == self.fallback.name else None

    def act_from(self, obs: np.ndarray, u_e: np.ndarray, u_a: np.ndarray) -> np.ndarray:
        return self._choose(obs, lambda: self.fallback.act_from(obs, u_e, u_a))

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self._choose(obs, lambda: self.fallback.act(obs))

    def _choose(self, obs: np.ndarray, fall_back: Callable[[], np.ndarray]) -> np.ndarray:
        row = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        allowed, best = self.choose_many(row)
        self.allowed = int(allowed[0])
        if best[0] < 0:
            self._decided = self.fallback.name
            return fall_back()
        self._decided = self.name
        return self.actions[best[0]].copy()

    def choose_many(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For n observations (float32 rows): how many candidates score under the release threshold, and
        the index of the best risk among them (-1 where none does); one candidate pass for all n x K."""
        k = len(self.actions)
        rows = np.repeat(obs, k, axis=0)
        risk, u_e, u_a = self.candidates(rows, np.tile(self.actions, (len(obs), 1)))
        s_e, s_a = self.normaliser.score(np.asarray(u_e, np.float64), np.asarray(u_a, np.float64))
        ok = (scores(self.monitor.channel, s_e, s_a) < self.monitor.release).reshape(-1, k)
        best = np.argmax(np.where(ok, np.asarray(risk).reshape(-1, k), -np.inf), axis=1)
        return ok.sum(axis=1), np.where(ok.any(axis=1), best, -1)


def _descend(ctx: ContingencyContext) -> Controller:
    return DescendUncertainty(ctx.scenario, ctx.source, ctx.normaliser, ctx.monitor.channel)


def _confident(ctx: ContingencyContext) -> Controller:
    if ctx.candidates is None:
        raise ConfigError("--contingency confident-action: needs the agent's critics for candidate actions")
    fallback = DescendUncertainty(ctx.scenario, ctx.source, ctx.normaliser, ctx.monitor.channel)
    return ConfidentAction(ctx.candidates, ctx.normaliser, ctx.monitor, fallback)


CONTINGENCIES: dict[str, Callable[[ContingencyContext], Controller]] = {
    "descend-uncertainty": _descend,
    "confident-action": _confident,
    "baseline": lambda ctx: BaselineController(ctx.scenario),
    "hold-heading": lambda ctx: HoldHeading(),
}
# Those that read the aircraft's position from the observation (they need a detector in the scenario).
NEEDS_POSITION = ("descend-uncertainty", "confident-action")


def register_contingency(name: str, factory: Callable[[ContingencyContext], Controller]) -> None:
    """Make `factory` available as `--contingency name` (a later registration replaces an earlier one)."""
    CONTINGENCIES[name] = factory


def check_contingency(name: str, scenario: Scenario | None = None, option: str = "--contingency") -> str:
    if name not in CONTINGENCIES:
        raise ConfigError(f"{option} {name}: must be one of {', '.join(CONTINGENCIES)}")
    if scenario is not None and name in NEEDS_POSITION and not scenario.detectors:
        raise ConfigError(
            f"{option} {name}: scenario {scenario.name} has no detector, so the aircraft's position cannot "
            "be read from its observation; use baseline or hold-heading"
        )
    return name


def make_contingency(name: str, context: ContingencyContext) -> Controller:
    """The contingency `name` built for `context`."""
    return CONTINGENCIES[check_contingency(name, context.scenario)](context)
