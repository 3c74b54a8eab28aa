"""The monitored flight batched over a vector env's aircraft: one monitored episode per sub-env, all M
aircraft scored together each decision.

`fly_monitored_batch(env, scenario, policy=..., source=..., normaliser=..., gate=...)` flies what
`fly_episode(env_i, monitored_controller(...))` flies for each aircraft i, with the same `Episode` records
(controller lane, u_e/u_a/u_e_norm/u_a_norm/threshold series, switch events with step, time, position,
reason, channel and values, outcome, failure). Sub-env i is reset with seed + i, as `fly_batch` does, so
two arms flown with the same seed start every aircraft identically (paired starts).

Per decision:
1. one forward of the uncertainty source on every running aircraft's observation plus the probe rows of
   the aircraft whose contingency flew the decision before and asks for rows (descend-uncertainty's 4 x H,
   confident-action's fallback): what `SwitchingController` puts in its batch, here for all M at once;
2. the normaliser on those arrays, the gate (a `BatchMonitor`, or the `RandomSwitching` control) on the
   scores: who flies each aircraft;
3. the contingency for the engaged ones, in batched calls: confident-action's K candidates of every engaged
   aircraft in one candidate pass, and the probe rows of the aircraft that engage at this very decision
   (or that fall back without rows in step 1) in one more forward. The single loop makes the same extra
   calls one aircraft at a time (it cannot know before scoring who will engage).

Every per-aircraft computation is the array code the single loop runs with n = 1 (the contingencies'
`*_many` methods, `Locator.many`), so with an elementwise uncertainty source each aircraft equals the single
loop bit for bit. With a trained agent, forwards of differently shaped batches may take different BLAS
kernels, so values agree to float32 rounding only.

`fly_alone_batch` flies a policy or the baseline alone with the same records (scores kept when a source is
given, events empty): the counterfactual arms. `fly_arm(env, scenario, Arm(...), ...)` flies any of them
by description (policy, baseline, monitor, random).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.callables import PolicyUncertainty
from flightuq.channels import POLICY
from flightuq.controllers.base import Controller, HoldHeading
from flightuq.controllers.baseline import BaselineController
from flightuq.deployment.batch_monitor import BatchMonitor, GateStep
from flightuq.deployment.contingencies import (
    CandidateSource,
    ConfidentAction,
    DescendUncertainty,
    check_contingency,
)
from flightuq.deployment.normalisation import Normaliser
from flightuq.deployment.random_switching import RandomSwitching
from flightuq.episodes.batched import BatchRecord
from flightuq.episodes.episode import Episode, SwitchEvent
from flightuq.scenario import Scenario

Gate = BatchMonitor | RandomSwitching
PAD_ROWS = 32  # the source sees row counts in steps of this (`_padded`)


# -- contingencies over a batch ----------------------------------------------------------------------


@dataclass
class Early:
    """The probe values that rode in the decision's main forward, per engaged aircraft: `have` (k,) says
    whose did; their (u_e, u_a) rows are (k, rows per aircraft), NaN where not."""

    have: np.ndarray
    u_e: np.ndarray
    u_a: np.ndarray

    def __getitem__(self, at: np.ndarray) -> Early:
        return Early(self.have[at], self.u_e[at], self.u_a[at])


class _Batched:
    """A contingency over the engaged aircraft of a batch: `wants_rows` (its rows ride in the main
    forward), `rows(obs)` (`rows_per_aircraft` each), and `act(obs, idx, early)` -> (actions (k, 1),
    names (k,))."""

    rows_per_aircraft = 0

    def reset(self, n: int) -> None:
        """A new batch of n aircraft."""

    def wants_rows(self, idx: np.ndarray) -> np.ndarray:
        return np.zeros(len(idx), dtype=bool)

    def rows(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((0, obs.shape[1]), dtype=np.float32)

    def act(self, obs: np.ndarray, idx: np.ndarray, early: Early) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class _Stateless(_Batched):
    """Any batchable controller (baseline, hold-heading, a user's) as a contingency."""

    def __init__(self, controller: Controller) -> None:
        self.controller = controller

    def act(self, obs: np.ndarray, idx: np.ndarray, early: Early) -> tuple[np.ndarray, np.ndarray]:
        action = np.asarray(self.controller.act(obs), dtype=np.float32).reshape(len(obs), -1)
        return action, np.full(len(obs), self.controller.decided_by(), dtype=object)


class _Descend(_Batched):
    """descend-uncertainty for the engaged aircraft: located, probed and turned in arrays."""

    def __init__(self, descend: DescendUncertainty, source: PolicyUncertainty) -> None:
        self.descend, self.source = descend, source
        self.rows_per_aircraft = 4 * len(descend.headings)

    def wants_rows(self, idx: np.ndarray) -> np.ndarray:
        return np.ones(len(idx), dtype=bool)

    def rows(self, obs: np.ndarray) -> np.ndarray:
        lat, lon, _ = self.descend.locate.many(obs)
        return self.descend.rows_around_many(lat, lon)

    def act(self, obs: np.ndarray, idx: np.ndarray, early: Early) -> tuple[np.ndarray, np.ndarray]:
        return self.descend_from(obs, early), np.full(len(obs), self.descend.name, dtype=object)

    def descend_from(self, obs: np.ndarray, early: Early) -> np.ndarray:
        """Actions for `obs`; the probe rows not in `early` scored in one call."""
        lat, lon, heading = self.descend.locate.many(obs)
        u_e, u_a = early.u_e.copy(), early.u_a.copy()
        late = ~early.have
        if late.any():
            e, a = self.source(self.descend.rows_around_many(lat[late], lon[late]))
            u_e[late], u_a[late] = (np.asarray(v, np.float64).reshape(int(late.sum()), -1) for v in (e, a))
        target, _, _ = self.descend.descent_many(u_e.ravel(), u_a.ravel())
        return self.descend.turn_toward(heading, target)


class _Confident(_Batched):
    """confident-action for the engaged aircraft: one candidate pass for all, the fallback batched."""

    def __init__(self, chooser: ConfidentAction, fallback: _Descend) -> None:
        self.chooser, self.fallback = chooser, fallback
        self.rows_per_aircraft = fallback.rows_per_aircraft
        self.fell_back = np.zeros(0, dtype=bool)  # per aircraft: its last contingency decision fell back

    def reset(self, n: int) -> None:
        self.fell_back = np.zeros(n, dtype=bool)

    def wants_rows(self, idx: np.ndarray) -> np.ndarray:
        return self.fell_back[idx]

    def rows(self, obs: np.ndarray) -> np.ndarray:
        return self.fallback.rows(obs)

    def act(self, obs: np.ndarray, idx: np.ndarray, early: Early) -> tuple[np.ndarray, np.ndarray]:
        _, best = self.chooser.choose_many(np.asarray(obs, dtype=np.float32))
        actions = np.empty((len(obs), 1), dtype=np.float32)
        names = np.full(len(obs), self.chooser.name, dtype=object)
        confident = best >= 0
        actions[confident] = self.chooser.actions[best[confident]]
        falls = ~confident
        if falls.any():
            actions[falls] = self.fallback.descend_from(obs[falls], early[falls])
            names[falls] = self.fallback.descend.name
        self.fell_back[idx] = falls
        return actions, names


def batched_contingency(
    name: str | Controller,
    scenario: Scenario,
    source: PolicyUncertainty | None,
    normaliser: Normaliser | None,
    gate: Any,
    candidates: CandidateSource | None = None,
) -> _Batched:
    """The contingency `name` (descend-uncertainty, confident-action, baseline, hold-heading) for a batch,
    or a batchable `Controller` as it is."""
    if not isinstance(name, str):
        if not getattr(name, "batchable", False):
            raise ValueError(f"contingency {name.name!r} keeps per-episode state; fly it with fly_episode")
        return _Stateless(name)
    check_contingency(name, scenario)
    if name == "baseline":
        return _Stateless(BaselineController(scenario))
    if name == "hold-heading":
        return _Stateless(HoldHeading())
    if name not in ("descend-uncertainty", "confident-action"):
        raise ValueError(
            f"contingency {name!r}: a registered contingency flies with fly_episode; pass a batchable Controller"
        )
    if source is None or normaliser is None:
        raise ValueError(f"contingency {name}: needs the uncertainty source and the normaliser")
    descend = _Descend(DescendUncertainty(scenario, source, normaliser, gate.channel), source)
    if name == "descend-uncertainty":
        return descend
    if candidates is None:
        candidates = getattr(source, "candidates", None)
    if candidates is None:
        raise ValueError("contingency confident-action: needs the agent's candidate scorer")
    if not math.isfinite(gate.release):
        raise ValueError("contingency confident-action: needs a finite release threshold on the gate")
    chooser = ConfidentAction(candidates, normaliser, gate, descend.descend)  # type: ignore[arg-type]
    return _Confident(chooser, descend)


# -- the one forward ------------------------------------------------------------------------------------


def policy_and_scores(
    policy: Controller, source: PolicyUncertainty | None, obs: np.ndarray, probes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The policy's env actions on `obs` (k, 1) and the source's (u_e, u_a) on `obs` then `probes` (float64).

    The seam for a one-forward inference entry: today the policy acts on its rows and the source scores all
    rows (for a trained agent the actor runs on the policy rows twice, once inside the source for pi(s)).
    Where the source offers `policy_and_uncertainty(rows) -> (agent_action, u_e, u_a)` for the very agent
    the policy flies (`source.agent is policy.agent`), that one call gives both. Rows are padded to a
    multiple of PAD_ROWS (the padding's values are dropped)."""
    if source is None:
        return np.asarray(policy.act(obs), np.float32).reshape(len(obs), -1), np.empty(0), np.empty(0)
    rows = _padded(obs if not len(probes) else np.vstack([obs, probes]))
    joint = getattr(source, "policy_and_uncertainty", None)
    agent = getattr(policy, "agent", None)
    if joint is not None and agent is not None and getattr(source, "agent", None) is agent:
        from flightuq.agent.spaces import to_env_action

        agent_action, u_e, u_a = joint(rows)
        action = to_env_action(np.asarray(agent_action)[: len(obs)], agent.action_low, agent.action_high)
    else:
        action = policy.act(obs)
        u_e, u_a = source(rows)
    action = np.asarray(action, dtype=np.float32).reshape(len(obs), -1)
    n = len(obs) + len(probes)
    return action, np.asarray(u_e, np.float64)[:n], np.asarray(u_a, np.float64)[:n]


def _padded(rows: np.ndarray) -> np.ndarray:
    """`rows` and copies of its first row up to a multiple of PAD_ROWS: the batch's row count changes every
    decision, and the agent's inference kernel keeps work buffers per row count; this bounds how many."""
    extra = -len(rows) % PAD_ROWS
    return rows if not extra else np.vstack([rows, np.repeat(rows[:1], extra, axis=0)])


# -- the loops ------------------------------------------------------------------------------------------


def fly_monitored_batch(
    env: Any,
    scenario: Scenario,
    *,
    policy: Controller,
    source: PolicyUncertainty,
    normaliser: Normaliser,
    gate: Gate,
    contingency: str | Controller = "descend-uncertainty",
    candidates: CandidateSource | None = None,
    seed: int = 0,
) -> list[Episode]:
    """One monitored episode per sub-env of the vector env `env` (closed by the caller), sub-env i reset
    with seed + i; `policy` must be batchable (a trained agent's `AgentController`, a function).

    `gate`: `BatchMonitor(channel, engage, release, dwell)` (the uncertainty monitor) or
    `RandomSwitching(...)` (the control that ignores the scores); `contingency` by name or a batchable
    controller; `candidates(obs, env_actions) -> (risk, u_e, u_a)` serves confident-action (default:
    `source.candidates`)."""
    return _fly(env, scenario, policy, source, normaliser, gate, contingency, candidates, seed)


def fly_alone_batch(
    env: Any,
    scenario: Scenario,
    controller: Controller,
    *,
    source: PolicyUncertainty | None = None,
    normaliser: Normaliser | None = None,
    seed: int = 0,
) -> list[Episode]:
    """`controller` alone (the policy, or the baseline: the counterfactual arms), with the monitored batch's
    records: with `source` (and `normaliser`) every decision's u_e, u_a (and scores) at (s, pi(s)) of the
    source's policy, the final state's NaN; no threshold; no events."""
    return _fly(env, scenario, controller, source, normaliser, None, None, None, seed)


def _fly(
    env: Any,
    scenario: Scenario,
    policy: Controller,
    source: PolicyUncertainty | None,
    normaliser: Normaliser | None,
    gate: Gate | None,
    contingency: str | Controller | None,
    candidates: CandidateSource | None,
    seed: int,
) -> list[Episode]:
    if not getattr(policy, "batchable", False):
        raise ValueError(f"controller {policy.name!r} keeps per-episode state; fly it with fly_episode")
    n = env.num_envs
    seeds = [seed + i for i in range(n)]
    fallback = None
    if gate is not None:
        # The draws cover every decision the env can take (its own scenario's limit where it has one).
        gate.reset(seeds, getattr(env, "scenario", scenario).timing.max_decisions + 1)
        assert contingency is not None
        fallback = batched_contingency(contingency, scenario, source, normaliser, gate, candidates)
        fallback.reset(n)
    policy.reset(seed)
    obs, info = env.reset(seed=seed)
    record = BatchRecord(n, info, seed)
    events: list[list[SwitchEvent]] = [[] for _ in range(n)]
    decided_before = np.full(n, POLICY, dtype=object)
    lanes: list[np.ndarray] = []
    while record.running.any():
        idx = np.flatnonzero(record.running)
        o = obs[idx]
        want = np.zeros(len(idx), dtype=bool)
        if fallback is not None and gate is not None:
            want = gate.engaged[idx] & fallback.wants_rows(idx)
        probes = fallback.rows(o[want]) if fallback is not None and want.any() else np.zeros((0, o.shape[1]))
        pol_action, all_e, all_a = policy_and_scores(policy, source, o, probes)
        k = len(idx)
        action = np.zeros((n, pol_action.shape[1]), dtype=np.float32)
        names = np.full(n, "", dtype=object)
        values: dict[str, np.ndarray] = {}
        if source is not None:
            u_e, u_a = all_e[:k], all_a[:k]
            values = {"u_e": u_e, "u_a": u_a}
            if normaliser is not None:
                s_e, s_a = normaliser.score(u_e, u_a)
                values.update(u_e_norm=np.asarray(s_e, np.float64), u_a_norm=np.asarray(s_a, np.float64))
        if gate is None:
            action[idx], names[idx] = pol_action, policy.decided_by()
        else:
            assert fallback is not None
            verdict = gate.step(idx, values["u_e_norm"], values["u_a_norm"])
            values["threshold"] = np.full(k, gate.engage)
            calm = ~verdict.engaged
            action[idx[calm]], names[idx[calm]] = pol_action[calm], POLICY
            engaged = np.flatnonzero(verdict.engaged)
            if engaged.size:
                # Each engaged aircraft's probe values from this forward (NaN rows: none in it).
                r, have = fallback.rows_per_aircraft, want[engaged]
                early = Early(have, np.full((len(engaged), r), np.nan), np.full((len(engaged), r), np.nan))
                if have.any():
                    block = (np.cumsum(want) - 1)[engaged[have]]  # the probe block of each
                    early.u_e[have] = all_e[k:].reshape(-1, r)[block]
                    early.u_a[have] = all_a[k:].reshape(-1, r)[block]
                act, who = fallback.act(o[engaged], idx[engaged], early)
                action[idx[engaged]], names[idx[engaged]] = act, who
            for j in np.flatnonzero(verdict.switched):
                i = int(idx[j])
                events[i].append(_event(record, i, decided_before[i], names[i], verdict, j, values, gate))
            decided_before[idx] = names[idx]
        lanes.append(names)
        record.decision(**{key: _spread(n, idx, v) for key, v in values.items()})
        obs, reward, terminated, truncated, info = env.step(action)
        record.step(action, reward, terminated, truncated, info)
    return record.episodes(np.stack(lanes), events if gate is not None else None)


def _spread(n: int, idx: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values of the running aircraft `idx` as an (n,) array, NaN elsewhere."""
    out = np.full(n, np.nan)
    out[idx] = values
    return out


def _event(
    record: BatchRecord,
    i: int,
    before: str,
    after: str,
    verdict: GateStep,
    j: int,
    values: dict[str, np.ndarray],
    gate: Gate,
) -> SwitchEvent:
    """The switch of aircraft i at its decision `record.length[i]`, placed as the single loop places it."""
    state = record.state
    telemetry = {key: float(values[key][j]) for key in ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold")}
    return SwitchEvent(
        step=int(record.length[i]),
        sim_time_s=float(state["sim_time_s"][i]),
        from_controller=str(before),
        to_controller=str(after),
        values={"score": float(verdict.score[j]), **telemetry, "release": gate.release},
        lat_deg=float(state["lat_deg"][i]),
        lon_deg=float(state["lon_deg"][i]),
        reason=verdict.reasons[j],
        channel="epistemic" if verdict.epistemic[j] else "aleatoric",
    )


ARM_KINDS = ("policy", "baseline", "monitor", "random")


@dataclass(frozen=True)
class Arm:
    """One arm of a deployment comparison: the policy alone, the baseline alone, the policy behind the
    monitor (`channel`, `engage`, `release`, `dwell`, `contingency`), or behind the random-switching control
    (`rate`, `mean_hold`; `channel` and `release` for confident-action's filter)."""

    kind: str
    channel: str = "both"
    engage: float = math.nan
    release: float | None = None
    dwell: int = 1
    contingency: str = "descend-uncertainty"
    rate: float = math.nan
    mean_hold: float = math.nan

    def __post_init__(self) -> None:
        if self.kind not in ARM_KINDS:
            raise ValueError(f"arm kind {self.kind!r}: must be one of {', '.join(ARM_KINDS)}")

    def gate(self) -> Gate | None:
        if self.kind == "monitor":
            return BatchMonitor(self.channel, self.engage, self.release, self.dwell)
        if self.kind == "random":
            release = math.nan if self.release is None else self.release
            return RandomSwitching(self.rate, self.mean_hold, channel=self.channel, release=release)
        return None


def fly_arm(
    env: Any,
    scenario: Scenario,
    arm: Arm,
    *,
    policy: Controller,
    source: PolicyUncertainty | None,
    normaliser: Normaliser,
    candidates: CandidateSource | None = None,
    seed: int = 0,
) -> list[Episode]:
    """`arm` flown on the M starts seed, seed + 1, ... of the vector env `env`: the same starts for every arm
    given the same seed. Every arm keeps the policy's scores at each decision (the alone arms too), unless
    `source` is None (the alone arms only: a monitored arm needs it)."""
    gate = arm.gate()
    if gate is None:
        flown = BaselineController(scenario) if arm.kind == "baseline" else policy
        scored = {"source": source, "normaliser": normaliser} if source is not None else {}
        return fly_alone_batch(env, scenario, flown, seed=seed, **scored)
    if source is None:
        raise ValueError(f"fly_arm: a {arm.kind} arm needs an uncertainty source")
    return fly_monitored_batch(
        env,
        scenario,
        policy=policy,
        source=source,
        normaliser=normaliser,
        gate=gate,
        contingency=arm.contingency,
        candidates=candidates,
        seed=seed,
    )
