"""The single-env episode loop: fly one episode with a controller and return its `Episode`."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.controllers.base import Controller
from flightuq.envs.info_keys import STATE_INFO_KEYS, WEATHER_INFO_KEYS
from flightuq.episodes.episode import Episode, SwitchEvent

TELEMETRY_KEYS = ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold")
REPLAY = "replay"  # the controller name of actions replayed open loop


def fly_episode(
    env: gym.Env,
    controller: Controller,
    *,
    index: int = 0,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    actions: np.ndarray | None = None,
) -> Episode:
    """Fly until the episode ends. With `actions`, replay them (open loop, controller name "replay")
    instead of asking the controller; when they run out the controller takes over."""
    t0 = time.perf_counter()
    controller.reset(seed)
    obs, info = env.reset(seed=seed, options=options)
    infos, observations, rewards, terms = [info], [obs], [0.0], [{}]
    taken: list[float] = []
    names: list[str] = []
    telemetry: list[dict[str, float]] = []
    events: list[SwitchEvent] = []
    pop_events = getattr(controller, "pop_events", None)
    read_telemetry = getattr(controller, "telemetry", None)
    while True:
        k = len(taken)
        if actions is not None and k < len(actions):
            action, name = actions[k], REPLAY
        else:
            action, name = controller.act(obs), controller.decided_by()
            if read_telemetry is not None:
                telemetry.append(read_telemetry())
            if pop_events is not None:
                events += [_placed(e, k, info) for e in pop_events()]
        action = np.asarray(action, dtype=np.float32).reshape(1)
        obs, reward, terminated, truncated, info = env.step(action)
        taken.append(float(action[0]))
        names.append(name)
        infos.append(info)
        observations.append(obs)
        rewards.append(float(reward))
        terms.append(info.get("reward_terms", {}))
        if terminated or truncated:
            break
    series: dict[str, Any] = {key: [i.get(key, np.nan) for i in infos] for key in STATE_INFO_KEYS}
    series.update({key: [weather_value(i, key) for i in infos] for key in WEATHER_INFO_KEYS})
    series["step"] = np.arange(len(infos))
    series["reward"] = rewards
    series["action"] = [*taken, np.nan]
    series["controller"] = [*names, names[-1]]
    series.update(_telemetry_series(telemetry, len(infos)) if len(telemetry) == len(taken) else {})
    if "u_e" not in series and (uncertainty_at := getattr(controller, "uncertainty_at", None)) is not None:
        # The critics' view of every state (the final one's too) at the policy's action, in one batch.
        series["u_e"], series["u_a"] = uncertainty_at(np.array(observations))
    return Episode(
        **series,
        reward_terms=_term_series(terms),
        outcome=info.get("outcome", "truncated"),
        events=events if pop_events is not None else None,
        index=index,
        seed=seed,
        failure=info.get("failure"),
        wall_s=time.perf_counter() - t0,
    )


def weather_value(info: dict[str, Any], key: str) -> Any:
    """`info[key]` (a scalar, or per sub-env an array), or what its absence means: still air, where the
    track is the heading (NaN without one) and there is no drift, turbulence or wind."""
    if key in info:
        return info[key]
    if key == "track_deg":
        return info.get("heading_deg", np.nan)
    return 0


def _placed(event: SwitchEvent, decision: int, info: dict[str, Any]) -> SwitchEvent:
    """The event at the decision it happened, with the loop's time and position."""
    return dataclasses.replace(
        event,
        step=decision,
        sim_time_s=float(info.get("sim_time_s", np.nan)),
        lat_deg=float(info.get("lat_deg", np.nan)),
        lon_deg=float(info.get("lon_deg", np.nan)),
    )


def _telemetry_series(rows: list[dict[str, float]], n: int) -> dict[str, np.ndarray]:
    """The controller's per-decision values; the final state, where no decision was made, is NaN."""
    out = {}
    for key in TELEMETRY_KEYS:
        if rows and all(key in r for r in rows):
            out[key] = np.array([*(r[key] for r in rows), np.nan])[:n]
    return out


def _term_series(terms: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-term rewards per state (0 at the start, where nothing was earned)."""
    names = {k for t in terms for k in t}
    return {k: np.array([float(t.get(k, 0.0)) for t in terms]) for k in sorted(names)}
