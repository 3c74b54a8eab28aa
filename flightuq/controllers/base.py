"""The `Controller` protocol: what flies an episode, whoever it is (a heuristic, a trained policy, a monitor).

A controller maps observations to env actions. The episode loops ask it, after each decision, who made that
decision (`decided_by`: a switching controller hands control between others) and, where it has them, for
its uncertainty and its events. Everything optional is looked up with `getattr`, so a user's controller
needs only `name`, `reset` and `act`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Controller(Protocol):
    """obs (size,) -> action (1,), or a batch (n, size) -> (n, 1) where `batchable`.

    Optional members the loops use when present:
    - `uncertainty_at(obs (n, size)) -> (u_e (n,), u_a (n,))`: the critics' view of each state at the
      controller's own policy action, for the per-decision uncertainty series;
    - `uncertainty(obs, action) -> (u_e, u_a)`: the same for given actions;
    - `telemetry() -> dict[str, float]`: values of the last decision to keep as series (u_e, u_a,
      u_e_norm, u_a_norm, threshold);
    - `pop_events() -> list[flightuq.episodes.SwitchEvent]`: switches since the last call (the loop adds time and position).
    """

    name: str
    batchable: bool

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...

    def decided_by(self) -> str: ...


class StatelessController:
    """Base for controllers whose action depends on the observation alone (so they fly batches too)."""

    name = "controller"
    batchable = True

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def decided_by(self) -> str:
        return self.name

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(obs)


class HoldHeading(StatelessController):
    """Keep the current heading: no heading change, ever (a contingency that needs nothing)."""

    name = "hold-heading"

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        return np.zeros((len(obs), 1) if obs.ndim == 2 else (1,), dtype=np.float32)


class FunctionController(StatelessController):
    """A plain function of observations as a controller (a policy under evaluation, a test's lambda).

    With `uncertainty(obs, action)` it also reports the critics' view at its own actions, mapped by
    `to_agent_action` into the critics' action space where that differs from the env's."""

    def __init__(
        self,
        policy: Callable[[np.ndarray], np.ndarray],
        name: str = "policy",
        uncertainty: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
        to_agent_action: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.policy = policy
        self.name = name
        self._uncertainty = uncertainty
        self._to_agent_action = to_agent_action or (lambda action: action)
        if uncertainty is not None:
            self.uncertainty_at = self._uncertainty_at

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim == 2:
            return np.asarray(self.policy(obs))
        return np.asarray(self.policy(obs[None]))[0]

    def _uncertainty_at(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert self._uncertainty is not None
        batch = np.atleast_2d(obs)
        return self._uncertainty(batch, self._to_agent_action(np.atleast_2d(self.act(batch))))
