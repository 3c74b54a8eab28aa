"""`monitored_controller`: a policy, its uncertainty source and a named contingency behind one monitor."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from flightuq.callables import PolicyUncertainty
from flightuq.controllers.base import Controller
from flightuq.deployment.contingencies import ContingencyContext, make_contingency
from flightuq.deployment.monitor import Monitor
from flightuq.deployment.normalisation import Normaliser
from flightuq.deployment.position import Locator
from flightuq.deployment.switching import SwitchCallback, SwitchingController
from flightuq.scenario import Scenario


def monitored_controller(
    scenario: Scenario,
    source: PolicyUncertainty,
    normaliser: Normaliser,
    *,
    policy: Controller,
    channel: str,
    engage: float,
    release: float | None = None,
    dwell: int = 1,
    contingency: str = "descend-uncertainty",
    on_switch: Sequence[SwitchCallback] = (),
) -> SwitchingController:
    """`policy` behind the monitor on `source`'s scores; `source.candidates`, where the source has it (an
    `AgentSource`), serves confident-action."""
    monitor = Monitor(channel, engage, release, dwell)
    candidates: Any = getattr(source, "candidates", None)
    context = ContingencyContext(scenario, source, normaliser, monitor, candidates)
    fallback = make_contingency(contingency, context)
    return SwitchingController(
        policy,
        fallback,
        source,
        normaliser,
        monitor,
        on_switch=on_switch,
        locate=Locator(scenario) if scenario.detectors else None,
        decision_interval_s=scenario.timing.decision_interval_s,
    )
