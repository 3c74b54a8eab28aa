"""`SwitchingController`: the deployed policy behind the uncertainty monitor, as one `Controller`.

Every decision: the source gives (u_e, u_a) at (s, pi(s)) for the current observation, the normaliser turns
them into scores, the `Monitor` decides who flies, and that controller acts. A change of controller is a
`SwitchEvent` (kept for the episode via `pop_events`, and sent at once to every `on_switch` callback, e.g. an
operator display); `telemetry()` gives the decision's raw and normalised values and the threshold.

A contingency that queries the same source may offer `query_rows(obs) -> rows | None` and `act_from(obs,
u_e, u_a) -> action`: while it flies, its rows are scored in the monitor's own batch (one forward a
decision); None means it needs none this decision (then `act` is called).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from flightuq.callables import PolicyUncertainty
from flightuq.channels import POLICY
from flightuq.controllers.base import Controller
from flightuq.deployment.monitor import Monitor, Verdict
from flightuq.deployment.normalisation import Normaliser
from flightuq.episodes.episode import SwitchEvent

SwitchCallback = Callable[[SwitchEvent], None]


class SwitchingController:
    """`policy` while the monitor is calm, `contingency` while it is engaged (see the module docstring).

    `locate(obs) -> (lat, lon, heading)` and `decision_interval_s` place the events sent to callbacks
    live; the episode loop later replaces step, time and position with its own (the same decision)."""

    batchable = False

    def __init__(
        self,
        policy: Controller,
        contingency: Controller,
        source: PolicyUncertainty,
        normaliser: Normaliser,
        monitor: Monitor,
        *,
        on_switch: Sequence[SwitchCallback] = (),
        locate: Callable[[np.ndarray], tuple[float, float, float]] | None = None,
        decision_interval_s: float = math.nan,
    ) -> None:
        self.policy, self.contingency = policy, contingency
        self.source, self.normaliser, self.monitor = source, normaliser, monitor
        self.on_switch: list[SwitchCallback] = list(on_switch)
        self.locate = locate
        self.decision_interval_s = decision_interval_s
        self.name = f"monitored:{getattr(contingency, 'name', 'contingency')}"
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.policy.reset(seed)
        self.contingency.reset(seed)
        self.monitor.reset()
        self._decision = 0
        self._decided = POLICY
        self._events: list[SwitchEvent] = []
        self._telemetry: dict[str, float] = {}

    def set_threshold(self, engage: float, release: float | None = None) -> None:
        """Change the thresholds from the next decision (an operator's or a schedule's call)."""
        self.monitor.set_threshold(engage, release)

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        # While the contingency flies, the rows its own query needs ride in the monitor's batch.
        query = getattr(self.contingency, "query_rows", None)
        extra = query(obs) if self.monitor.engaged and query is not None else None
        all_e, all_a = self.source(obs[None] if extra is None else np.vstack([obs[None], extra]))
        u_e, u_a = float(all_e[0]), float(all_a[0])
        s_e, s_a = (float(s) for s in self.normaliser.score(u_e, u_a))
        verdict = self.monitor.step(s_e, s_a)
        if not verdict.engaged:
            action, decided = self.policy.act(obs), POLICY
        else:
            c = self.contingency
            action = c.act(obs) if extra is None else c.act_from(obs, all_e[1:], all_a[1:])
            decided = c.decided_by()
        self._telemetry = {
            "u_e": u_e,
            "u_a": u_a,
            "u_e_norm": s_e,
            "u_a_norm": s_a,
            "threshold": verdict.engage,
        }
        if verdict.switched:
            self._switch(obs, verdict, self._decided, decided)
        self._decided = decided
        self._decision += 1
        return action

    def decided_by(self) -> str:
        return self._decided

    def telemetry(self) -> dict[str, float]:
        return dict(self._telemetry)

    def pop_events(self) -> list[SwitchEvent]:
        events, self._events = self._events, []
        return events

    def _switch(self, obs: np.ndarray, verdict: Verdict, before: str, after: str) -> None:
        lat, lon = (self.locate(obs)[:2]) if self.locate is not None else (math.nan, math.nan)
        event = SwitchEvent(
            step=self._decision,
            sim_time_s=self._decision * self.decision_interval_s,
            from_controller=before,
            to_controller=after,
            values={
                "score": verdict.score,
                **self._telemetry,
                "release": verdict.release,
            },
            lat_deg=lat,
            lon_deg=lon,
            reason=verdict.reason,
            channel=verdict.channel,
        )
        self._events.append(event)
        for callback in self.on_switch:
            callback(event)
