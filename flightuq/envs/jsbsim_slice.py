"""`JSBSimSlice`: a slice of a JSBSim vector env's aircraft, the code every worker runs (process or Ray actor).

A slice holds `count` `HeadingJSBSimEnv`s, aircraft `first` … `first + count - 1` of the vector env, and steps
them one after another with next-step autoreset: the step after an aircraft's episode ended resets it (its
env's own generator, unseeded, as `gymnasium.vector.SyncVectorEnv` does), returns the reset's observation and
info with reward 0, terminated and truncated False, and ignores its action. Results are arrays over the
slice's aircraft: observations (count, obs) float32, rewards float64, terminated and truncated bool, and an
info of arrays by key (`INFO_DTYPES`, `reward_terms` a dict of arrays, `outcome` and `failure` object arrays,
None where the aircraft has none), which `merge_info` joins over slices into the vector env's info.

Each step also returns `SliceTiming`: the seconds this slice spent inside its FDMs (`JSBSimDynamics.step`
and `.reset`: the `fdm.run()` loops, the trim, reading the state) and in the whole slice step, so the
vector env's overhead over the flight dynamics can be measured where it is paid.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from flightuq.dynamics.jsbsim_fdm import JSBSimDynamics
from flightuq.dynamics.state import AircraftState
from flightuq.envs.jsbsim_env import HeadingJSBSimEnv
from flightuq.scenario import Scenario, load_scenario

# The info keys of `KinematicVectorEnv` (its order) with the dtypes it gives them.
_F, _B, _I = np.float64, np.bool_, np.int64
INFO_DTYPES: dict[str, type] = {
    "p_d": _F,
    "nearest_detector_m": _F,
    "detected": _B,
    "success": _B,
    "decision": _I,
    "sim_time_s": _F,
    "lat_deg": _F,
    "lon_deg": _F,
    "heading_deg": _F,
    "bank_deg": _F,
    "altitude_m": _F,
    "airspeed_mps": _F,
    "wind_north_mps": _F,
    "wind_east_mps": _F,
    "track_deg": _F,
    "drift_deg": _F,
    "turbulence_level": _I,
}


class SliceTiming(NamedTuple):
    fdm_s: float  # inside the FDMs (JSBSimDynamics.step / .reset)
    slice_s: float  # the whole slice call, FDMs included


class SliceStep(NamedTuple):
    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, Any]
    timing: SliceTiming


class _TimedDynamics:
    """`JSBSimDynamics` whose step and reset add their seconds to `spent_s` (two clock reads per call)."""

    def __init__(self, dynamics: JSBSimDynamics) -> None:
        self.inner = dynamics
        self.spent_s = 0.0

    def reset(self, *args: Any, **kwargs: Any) -> AircraftState:
        return self._timed(self.inner.reset, *args, **kwargs)

    def step(self, *args: Any, **kwargs: Any) -> AircraftState:
        return self._timed(self.inner.step, *args, **kwargs)

    def _timed(self, call: Callable[..., AircraftState], *args: Any, **kwargs: Any) -> AircraftState:
        t0 = time.perf_counter()
        try:
            return call(*args, **kwargs)
        finally:
            self.spent_s += time.perf_counter() - t0

    def __getattr__(self, name: str) -> Any:  # fdm, frames_per_decision, peaks, … of the real dynamics
        return getattr(self.inner, name)


class JSBSimSlice:
    """Aircraft `first` … `first + count - 1` of a JSBSim vector env (module docstring)."""

    def __init__(self, scenario: str | Scenario, first: int, count: int) -> None:
        scenario = load_scenario(scenario)
        self.first, self.count = first, count
        self._timed = [_TimedDynamics(JSBSimDynamics(scenario)) for _ in range(count)]
        self.envs = [HeadingJSBSimEnv(scenario, dynamics=d) for d in self._timed]  # type: ignore[arg-type]
        self._autoreset = np.zeros(count, dtype=bool)

    def reset(self, seeds: Sequence[int | None], options: dict[str, Any] | None = None) -> SliceStep:
        """Reset every aircraft, aircraft j with `seeds[j]` (its global seed, chosen by the vector env)."""
        t0, fdm0 = time.perf_counter(), self._fdm_s()
        results = [env.reset(seed=s, options=options) for env, s in zip(self.envs, seeds, strict=True)]
        self._autoreset[:] = False
        obs = np.stack([o for o, _ in results])
        zeros = np.zeros(self.count)
        info = _batch([i for _, i in results], stepped=False)
        timing = SliceTiming(self._fdm_s() - fdm0, time.perf_counter() - t0)
        return SliceStep(obs, zeros, zeros.astype(bool), zeros.astype(bool), info, timing)

    def step(self, actions: np.ndarray) -> SliceStep:
        """One decision of every aircraft (`actions` (count, 1)); the ones whose episode ended last step reset."""
        t0, fdm0 = time.perf_counter(), self._fdm_s()
        actions = np.asarray(actions).reshape(self.count, -1)
        obs, infos = [], []
        reward = np.zeros(self.count)
        terminated = np.zeros(self.count, dtype=bool)
        truncated = np.zeros(self.count, dtype=bool)
        for j, env in enumerate(self.envs):
            if self._autoreset[j]:
                o, info = env.reset()
            else:
                o, reward[j], terminated[j], truncated[j], info = env.step(actions[j])
            obs.append(o)
            infos.append(info)
        self._autoreset = terminated | truncated
        timing = SliceTiming(self._fdm_s() - fdm0, time.perf_counter() - t0)
        return SliceStep(np.stack(obs), reward, terminated, truncated, _batch(infos, stepped=True), timing)

    def where(self) -> dict[str, Any]:
        """The process id and host this slice flies in."""
        return where()

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _fdm_s(self) -> float:
        return sum(d.spent_s for d in self._timed)


def where() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname()}


def _batch(infos: list[dict[str, Any]], *, stepped: bool) -> dict[str, Any]:
    out: dict[str, Any] = {k: np.array([i[k] for i in infos], dtype=t) for k, t in INFO_DTYPES.items()}
    names = infos[0]["reward_terms"]
    out["reward_terms"] = {k: np.array([i["reward_terms"][k] for i in infos], dtype=_F) for k in names}
    if stepped:
        for key in ("outcome", "failure"):
            out[key] = np.array([i.get(key) for i in infos], dtype=object)
    return out


def merge_info(parts: list[dict[str, Any]], *, stepped: bool) -> dict[str, Any]:
    """The vector env's info from its slices' (in aircraft order), batched as `KinematicVectorEnv` batches it:
    each key with its `_key` mask, `reward_terms` nested with its masks inside, `outcome` masked to the
    aircraft whose episode ended this step, and `failure` (where any aircraft failed) masked to those."""
    info: dict[str, Any] = {k: np.concatenate([p[k] for p in parts]) for k in INFO_DTYPES}
    n = len(info["p_d"])
    mask = np.ones(n, dtype=bool)
    for key in list(info):
        info["_" + key] = mask
    names = parts[0]["reward_terms"]
    terms = {k: np.concatenate([p["reward_terms"][k] for p in parts]) for k in names}
    info["reward_terms"] = {**terms, **{"_" + k: mask for k in terms}}
    info["_reward_terms"] = mask
    if stepped:
        outcome = np.concatenate([p["outcome"] for p in parts])
        info["outcome"] = outcome
        info["_outcome"] = _present(outcome)
        failure = np.concatenate([p["failure"] for p in parts])
        if (failed := _present(failure)).any():
            info["failure"] = failure
            info["_failure"] = failed
    return info


def _present(values: np.ndarray) -> np.ndarray:
    return np.array([v is not None for v in values], dtype=bool)
