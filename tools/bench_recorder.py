"""Recorder overhead, as ratios measured in one run (no absolute targets are asserted).

1. Overhead on flown episodes: the baseline controller flies the kinematic env; the same episode is
   recorded step by step (`FlightRecorder.episode().add_step`) and in one go (`log_episode`). Reports
   recorder time / env time (target <= 5 %), timing the recorder calls themselves.
2. The same against JSBSim: the JSBSim env if present, otherwise JSBSim's c172p stepped at the scenario's
   FDM rate for one decision interval (the FDM cost alone, a lower bound on a JSBSim decision).
3. `send_columns` (the recorder) against per-row `rr.log` of the same content.

    nice python tools/bench_recorder.py [--episodes 20] [--jsbsim-decisions 20]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from flightuq.baseline import BaselineController
from flightuq.envs.heading_env import HeadingKinematicEnv
from flightuq.recording import EpisodeTrace, FlightRecorder, paths
from flightuq.recording import colors as rec_colors
from flightuq.recording.geometry import LocalFrame
from flightuq.scenario import Scenario, load_scenario


class Clock:
    """Accumulates time spent inside recorder calls."""

    def __init__(self) -> None:
        self.total = 0.0

    def call(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        self.total += time.perf_counter() - t
        return out


def fly(env: Any, controller: BaselineController, seed: int, episode: Any = None,
        clock: Clock | None = None) -> tuple[int, list[dict[str, Any]]]:
    """One episode; rows are what a command would record (state at each decision, reward for it)."""
    obs, info = env.reset(seed=seed)
    rows: list[dict[str, Any]] = []
    i = 0
    while True:
        obs_next, reward, terminated, truncated, info_next = env.step(controller(obs))
        row = dict(step=i, sim_time_s=info["sim_time_s"], lat_deg=info["lat_deg"], lon_deg=info["lon_deg"],
                   heading_deg=info["heading_deg"], altitude_m=info["altitude_m"],
                   airspeed_mps=info["airspeed_mps"], p_d=info["p_d"], reward=reward,
                   mode="heuristic" if info["p_d"] > 1e-3 else "policy")
        if episode is not None and clock is not None:
            clock.call(episode.add_step, **row)
        else:
            rows.append(row)
        obs, info, i = obs_next, info_next, i + 1
        if terminated or truncated:
            break
    if episode is not None and clock is not None:
        clock.call(episode.finish, info.get("outcome"))
    return i, rows


def bench_episodes(scenario: Scenario, episodes: int, out: Path) -> dict[str, float]:
    """Each episode is flown three times with the same seed: bare, recorded step by step
    (`episode().add_step`, what deployment does) and recorded in one go afterwards (`log_episode`, what
    `fly` does). Recorder time is timed around the recorder calls; env time is the bare flight."""
    env = HeadingKinematicEnv(scenario)
    controller = BaselineController(scenario)
    fly(env, controller, 0)  # warm-up
    env_s, steps_s, once_s, decisions = [], [], [], 0
    clock = Clock()
    with FlightRecorder(out / "bench_episodes.rrd", recording_id="bench", scenario=scenario) as rec:
        for k in range(episodes):
            t = time.perf_counter()
            n, rows = fly(env, controller, k)
            env_s.append(time.perf_counter() - t)
            clock.total = 0.0
            fly(env, controller, k, rec.episode(2 * k), clock)
            steps_s.append(clock.total)
            t = time.perf_counter()
            rec.log_episode(2 * k + 1, EpisodeTrace.from_rows(rows, outcome="success"))
            once_s.append(time.perf_counter() - t)
            decisions += n
        t = time.perf_counter()
    close_s = (time.perf_counter() - t) / 2  # shared by both ways of recording
    env_total = sum(env_s)
    return {"episodes": episodes, "decisions": decisions, "env_s": env_total,
            "steps_s": sum(steps_s) + close_s, "once_s": sum(once_s) + close_s,
            "steps_ratio": (sum(steps_s) + close_s) / env_total, "once_ratio": (sum(once_s) + close_s) / env_total,
            "steps_median": statistics.median(r / e for r, e in zip(steps_s, env_s, strict=True)),
            "once_median": statistics.median(r / e for r, e in zip(once_s, env_s, strict=True)),
            "steps_us_per_decision": 1e6 * (sum(steps_s) + close_s) / decisions}


def jsbsim_decision_s(scenario: Scenario, decisions: int) -> tuple[float, str]:
    """Seconds per decision on JSBSim: the env when it exists, else the bare FDM for one interval."""
    try:
        from flightuq.envs.jsbsim_env import HeadingJSBSimEnv  # type: ignore[import-not-found]
    except ImportError:
        import jsbsim

        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir())
        fdm.set_debug_level(0)
        fdm.load_model(scenario.aircraft.model)
        fdm.set_dt(1.0 / scenario.timing.fdm_rate_hz)
        fdm["ic/h-sl-ft"] = scenario.aircraft.altitude_m / 0.3048
        fdm["ic/vt-kts"] = scenario.aircraft.airspeed_mps / 0.514444
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        per_decision = round(scenario.timing.decision_interval_s * scenario.timing.fdm_rate_hz)
        t = time.perf_counter()
        for _ in range(decisions):
            for _ in range(per_decision):
                fdm.run()
        return (time.perf_counter() - t) / decisions, f"bare JSBSim {scenario.aircraft.model} FDM " \
                                                      f"({per_decision} steps/decision; no env yet)"
    env = HeadingJSBSimEnv(scenario)
    controller = BaselineController(scenario)
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(decisions):
        obs, _, terminated, truncated, _ = env.step(controller(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return (time.perf_counter() - t) / decisions, "JSBSim env"


def log_per_row(rec: rr.RecordingStream, key: str, trace: EpisodeTrace, frame: LocalFrame,
                map_track_every: int = 25) -> None:
    """The same content as FlightRecorder.log_episode, one `rr.log` per entity and decision."""
    local = frame.to_local(trace.lat_deg, trace.lon_deg)
    cols = rec_colors.controller_colors(trace.mode)
    for i in range(len(trace)):
        rec.set_time("step", sequence=int(trace.step[i]))
        rec.set_time("sim_time", duration=float(trace.sim_time_s[i]))
        rec.log(paths.map_aircraft(key), rr.GeoPoints(lat_lon=[[trace.lat_deg[i], trace.lon_deg[i]]],
                                                      colors=cols[i]))
        rec.log(paths.local_aircraft(key), rr.Points2D([local[i]], colors=cols[i]))
        if i > 0:
            rec.log(paths.local_track(key), rr.LineStrips2D([local[i - 1:i + 1]], colors=cols[i - 1]))
        for attr, quantity in paths.FLIGHT_SERIES.items():
            values = getattr(trace, attr)
            if values is not None:
                rec.log(paths.series(quantity, key), rr.Scalars(values[i]))
        if i == 0 or trace.mode[i] != trace.mode[i - 1]:
            rec.log(paths.controller(key), rr.StateChange(state=str(trace.mode[i])))
        if i % map_track_every == 0 and i > 0:
            rec.log(paths.map_track(key), rr.GeoLineStrings(lat_lon=[np.c_[trace.lat_deg[:i + 1],
                                                                          trace.lon_deg[:i + 1]]]))


def bench_columns_vs_rows(scenario: Scenario, trace: EpisodeTrace, out: Path, repeats: int) -> dict[str, float]:
    """Time to log one episode and flush it to the file; the recorder's setup (scene, layout) is excluded."""
    columns_s, rows_s = [], []
    for r in range(repeats):
        with FlightRecorder(out / f"columns_{r}.rrd", recording_id=f"columns-{r}", scenario=scenario) as rec:
            rec.flush()
            t = time.perf_counter()
            rec.log_episode(0, trace)
            rec.flush()
            columns_s.append(time.perf_counter() - t)
        with FlightRecorder(out / f"rows_{r}.rrd", recording_id=f"rows-{r}", scenario=scenario) as rec:
            rec.flush()
            t = time.perf_counter()
            log_per_row(rec._stream, paths.episode_key(0), trace, rec.frame)
            rec.flush()
            rows_s.append(time.perf_counter() - t)
    return {"columns_s": min(columns_s), "rows_s": min(rows_s), "ratio": min(rows_s) / min(columns_s)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--jsbsim-decisions", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario("paper")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        ep = bench_episodes(scenario, args.episodes, out)
        print(f"kinematic env, baseline controller: {ep['episodes']} episodes, {ep['decisions']} decisions, "
              f"env {ep['env_s']:.3f} s")
        for how, key in (("step by step (episode().add_step)", "steps"), ("in one go (log_episode)", "once")):
            print(f"  recorded {how}: {ep[key + '_s']:.3f} s, recorder / episode wall time "
                  f"{100 * ep[key + '_ratio']:.1f} % (median per episode {100 * ep[key + '_median']:.1f} %)")
        per_decision_s, source = jsbsim_decision_s(scenario, args.jsbsim_decisions)
        ratio = ep["steps_us_per_decision"] * 1e-6 / per_decision_s
        print(f"JSBSim: {1e3 * per_decision_s:.1f} ms/decision ({source}); recorder step by step "
              f"{ep['steps_us_per_decision']:.1f} us/decision")
        print(f"  recorder / episode wall time: {100 * ratio:.2f} % (target <= 5 %)")

        env = HeadingKinematicEnv(scenario)
        _, rows = fly(env, BaselineController(scenario), 0)
        trace = EpisodeTrace.from_rows(rows)
        cr = bench_columns_vs_rows(scenario, trace, out, args.repeats)
        print(f"one {len(trace)}-decision episode: send_columns {1e3 * cr['columns_s']:.1f} ms, "
              f"per-row rr.log {1e3 * cr['rows_s']:.1f} ms -> per-row is {cr['ratio']:.0f}x slower")


if __name__ == "__main__":
    main()
