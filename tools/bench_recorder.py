"""Recorder overhead, as ratios measured in one run (no absolute targets are asserted).

1. Overhead on flown episodes, end to end: the baseline controller flies K episodes of the kinematic env
   bare, and again while recording them, in one go after each episode (`log_episode`, what `fly` does)
   or step by step (`episode().add_step`, what deployment does). The recorded wall time runs from
   constructing the recorder to `close()` returning (the child's start-up and the wait for it to finish
   the file included), so overhead = recorded / bare - 1 (target <= 5 %). Bare and recorded runs
   alternate, `--repeats` times, each way with the recorder offloaded to a child process (`offload=True`)
   and in-process; medians are reported. "in recorder calls" is the time the caller spent
   inside recorder methods, construction and close() included (what offloading takes off its path); "the
   loop outside them" is how much slower the rest of the episode loop ran than the bare run.
2. The same against JSBSim: the JSBSim env if present, otherwise JSBSim's c172p stepped at the scenario's
   FDM rate for one decision interval (the FDM cost alone, a lower bound on a JSBSim decision).
3. Marginal and fixed cost: K = 5 and K = 80 episodes (`--counts`), bare and recorded (`log_episode`,
   in-process and offloaded), paired per repeat. The slope over K gives the recorder's cost per episode, the
   intercept its fixed cost per recorder (construction, scene, layout, close), each as a % of a bare
   episode: the median of the per-repeat slopes, and the slope of each run's fastest repeat (the least
   disturbed). Once with the baseline controller (the cheapest episode there is) and once with a
   policy-like controller that runs a small MLP forward (8 -> 256 -> 256 -> 2, one torch thread) per
   decision, as recorded evaluation and deployment episodes fly a policy.
4. The recorder's columnar sends against per-row `rr.log` of the same content.
5. With `--busy N`: N CPU-bound processes beside the run (no core free), K episodes bare, recorded by a
   child and recorded in-process, alternating; why the default logs in-process when no core is free.

The machine's other load changes absolute times; compare the ratios within one run, and repeat.

    nice python tools/bench_recorder.py [--episodes 20] [--repeats 5] [--counts 5 80] [--jsbsim-decisions 20]
        [--busy N]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from flightuq.controllers import BaselineController
from flightuq.envs.heading_env import HeadingKinematicEnv
from flightuq.episodes.episode import Episode
from flightuq.recording import FlightRecorder
from flightuq.recording.content import colors as rec_colors
from flightuq.recording.content import paths
from flightuq.recording.content.geometry import LocalFrame
from flightuq.recording.transport import placement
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


class PolicyLikeController:
    """The baseline controller's actions after one forward pass of a small MLP per decision, so episodes
    keep their length and cost what flying a trained policy (an actor of this size) costs."""

    def __init__(self, scenario: Scenario, obs_size: int = 8) -> None:
        import torch

        torch.set_num_threads(1)
        self._torch = torch
        self._net = torch.nn.Sequential(
            torch.nn.Linear(obs_size, 256),
            torch.nn.ReLU(),
            torch.nn.Linear(256, 256),
            torch.nn.ReLU(),
            torch.nn.Linear(256, 2),
        )
        self._baseline = BaselineController(scenario)

    def __call__(self, obs: np.ndarray) -> Any:
        with self._torch.no_grad():
            self._net(self._torch.as_tensor(obs, dtype=self._torch.float32)[None])
        return self._baseline(obs)


# With --core-series the episodes carry only the series every episode has, not the action, bank, nearest
# detector and reward terms the env also reports (what a recording held before those were drawn).
CORE_SERIES_ONLY = False


def fly(
    env: Any, controller: Callable[[Any], Any], seed: int, episode: Any = None, clock: Clock | None = None
) -> tuple[int, list[dict[str, Any]]]:
    """One episode; rows are what a command would record (state at each decision, reward for it)."""
    obs, info = env.reset(seed=seed)
    rows: list[dict[str, Any]] = []
    i = 0
    while True:
        action = controller(obs)
        obs_next, reward, terminated, truncated, info_next = env.step(action)
        row = dict(
            step=i,
            sim_time_s=info["sim_time_s"],
            lat_deg=info["lat_deg"],
            lon_deg=info["lon_deg"],
            heading_deg=info["heading_deg"],
            altitude_m=info["altitude_m"],
            airspeed_mps=info["airspeed_mps"],
            p_d=info["p_d"],
            reward=reward,
            controller="heuristic" if info["p_d"] > 1e-3 else "policy",
        )
        if not CORE_SERIES_ONLY:
            row.update(
                action=float(np.asarray(action).reshape(-1)[0]),
                bank_deg=info["bank_deg"],
                nearest_detector_m=info["nearest_detector_m"],
                reward_terms=info_next["reward_terms"],
            )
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


def as_episode(rows: list[dict[str, Any]], outcome: str | None = None) -> Episode:
    """The rows as the `Episode` a command builds, reward terms included."""
    terms = [row.pop("reward_terms", None) or {} for row in rows]
    names = dict.fromkeys(name for t in terms for name in t)
    by_term = {name: np.array([t.get(name, 0.0) for t in terms]) for name in names}
    return Episode.from_rows(rows, outcome=outcome, reward_terms=by_term)


def fly_bare(env: Any, controller: Callable[[Any], Any], episodes: int) -> tuple[float, int]:
    """Wall time of K episodes with their `Episode`s built (what `fly` does without recording), and
    decisions."""
    t = time.perf_counter()
    decisions = 0
    for k in range(episodes):
        n, rows = fly(env, controller, k)
        as_episode(rows, outcome="success")
        decisions += n
    return time.perf_counter() - t, decisions


def fly_recorded(
    env: Any,
    controller: Callable[[Any], Any],
    episodes: int,
    path: Path,
    scenario: Scenario,
    *,
    offload: bool,
    step_by_step: bool,
) -> tuple[float, float, float]:
    """Wall time of K recorded episodes, recorder construction to `close()` included, of `close()`, and
    the time spent inside the recorder's calls (construction and close included)."""
    t = time.perf_counter()
    rec = FlightRecorder(path, recording_id="bench", scenario=scenario, offload=offload)
    t_setup = time.perf_counter()
    clock = Clock()
    for k in range(episodes):
        if step_by_step:
            fly(env, controller, k, rec.episode(k), clock)
        else:
            _, rows = fly(env, controller, k)
            clock.call(rec.log_episode, k, as_episode(rows, outcome="success"))
    t_close = time.perf_counter()
    rec.close()
    end = time.perf_counter()
    return end - t, end - t_close, clock.total + (t_setup - t) + (end - t_close)


def bench_episodes(scenario: Scenario, episodes: int, repeats: int, out: Path) -> dict[str, Any]:
    """Median overhead per way of recording; each recorded run is timed next to a bare one."""
    env = HeadingKinematicEnv(scenario)
    controller = BaselineController(scenario)
    fly(env, controller, 0)  # warm-up
    ways = {(offload, steps): [] for offload in (True, False) for steps in (False, True)}
    closes: dict[tuple[bool, bool], list[float]] = {way: [] for way in ways}
    in_calls: dict[tuple[bool, bool], list[float]] = {way: [] for way in ways}
    outside: dict[tuple[bool, bool], list[float]] = {way: [] for way in ways}
    bare_s, decisions = [], 0
    for r in range(repeats):
        for way in ways:
            bare, decisions = fly_bare(env, controller, episodes)
            recorded, close_s, calls_s = fly_recorded(
                env, controller, episodes, out / f"e{r}.rrd", scenario, offload=way[0], step_by_step=way[1]
            )
            ways[way].append(recorded / bare - 1.0)
            closes[way].append(close_s)
            in_calls[way].append(calls_s / bare)
            outside[way].append((recorded - calls_s) / bare - 1.0)
            bare_s.append(bare)
    return {
        "episodes": episodes,
        "decisions": decisions,
        "bare_s": statistics.median(bare_s),
        "overhead": {way: statistics.median(v) for way, v in ways.items()},
        "spread": {way: (min(v), max(v)) for way, v in ways.items()},
        "close_s": {way: statistics.median(v) for way, v in closes.items()},
        "in_calls": {way: statistics.median(v) for way, v in in_calls.items()},
        # The episode loop's own time, outside the recorder's calls, against the bare run's.
        "outside": {way: statistics.median(v) for way, v in outside.items()},
    }


def bench_slope(
    scenario: Scenario,
    controller: Callable[[Any], Any],
    counts: tuple[int, int],
    repeats: int,
    out: Path,
    *,
    offload: bool = False,
) -> dict[str, float]:
    """Marginal recorder cost per episode and fixed cost per recorder, from bare and recorded runs of
    `counts[0]` and `counts[1]` episodes, paired per repeat (medians of the per-repeat estimates)."""
    env = HeadingKinematicEnv(scenario)
    fly(env, controller, 0)  # warm-up
    low, high = counts

    def slope(bare: dict[int, float], rec: dict[int, float]) -> tuple[float, float]:
        """(bare seconds per episode, recorder's extra seconds per episode) between the two counts."""
        bare_ep = (bare[high] - bare[low]) / (high - low)
        return bare_ep, (rec[high] - rec[low]) / (high - low) - bare_ep

    per_episode, marginal, fixed, overhead = [], [], [], {k: [] for k in counts}
    fastest_bare, fastest_rec = dict.fromkeys(counts, math.inf), dict.fromkeys(counts, math.inf)
    for r in range(repeats):
        bare, rec = {}, {}
        for k in counts:
            bare[k] = fly_bare(env, controller, k)[0]
            rec[k] = fly_recorded(
                env, controller, k, out / f"s{r}_{k}.rrd", scenario, offload=offload, step_by_step=False
            )[0]
            overhead[k].append(rec[k] / bare[k] - 1.0)
            fastest_bare[k] = min(fastest_bare[k], bare[k])
            fastest_rec[k] = min(fastest_rec[k], rec[k])
        bare_ep, extra_ep = slope(bare, rec)
        per_episode.append(bare_ep)
        marginal.append(extra_ep)
        fixed.append(rec[low] - bare[low] - low * extra_ep)
    bare_ep = statistics.median(per_episode)
    relative = [m / b for m, b in zip(marginal, per_episode, strict=True)]
    # The least disturbed estimate: the same slope from each run's fastest repeat (load only adds time,
    # as bench_agent's best-of rounds assume).
    fastest_bare_ep, fastest_extra_ep = slope(fastest_bare, fastest_rec)
    return {
        "marginal_fastest": fastest_extra_ep / fastest_bare_ep,
        "bare_episode_s": bare_ep,
        "marginal_s": statistics.median(marginal),
        "marginal": statistics.median(relative),
        # The per-repeat estimates' interquartile range: the slope of a noisy machine moves between repeats.
        "marginal_iqr": _quartiles(relative),
        "fixed_s": statistics.median(fixed),
        "fixed": statistics.median([f / b for f, b in zip(fixed, per_episode, strict=True)]),
        **{f"overhead_{k}": statistics.median(v) for k, v in overhead.items()},
    }


def _quartiles(values: list[float]) -> tuple[float, float]:
    if len(values) < 2:
        return values[0], values[0]
    q1, _, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, q3


def in_process_us_per_decision(scenario: Scenario, episodes: int, out: Path) -> float:
    """Recorder calls' own time per decision, step by step and in-process (what JSBSim's loop would wait)."""
    env = HeadingKinematicEnv(scenario)
    controller = BaselineController(scenario)
    clock, decisions = Clock(), 0
    with FlightRecorder(out / "steps.rrd", recording_id="steps", scenario=scenario, offload=False) as rec:
        for k in range(episodes):
            decisions += fly(env, controller, k, rec.episode(k), clock)[0]
        t = time.perf_counter()
    clock.total += time.perf_counter() - t
    return 1e6 * clock.total / decisions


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
        return (
            (time.perf_counter() - t) / decisions,
            f"bare JSBSim {scenario.aircraft.model} FDM ({per_decision} steps/decision; no env yet)",
        )
    env = HeadingJSBSimEnv(scenario)
    controller = BaselineController(scenario)
    obs, _ = env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(decisions):
        obs, _, terminated, truncated, _ = env.step(controller(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return (time.perf_counter() - t) / decisions, "JSBSim env"


def log_per_row(
    rec: rr.RecordingStream, key: str, trace: Episode, frame: LocalFrame, map_track_every: int = 25
) -> None:
    """The same content as FlightRecorder.log_episode, one `rr.log` per entity and decision."""
    local = frame.to_local(trace.lat_deg, trace.lon_deg)
    cols = rec_colors.controller_colors(trace.controller)
    for i in range(len(trace)):
        rec.set_time("step", sequence=int(trace.step[i]))
        rec.set_time("sim_time", duration=float(trace.sim_time_s[i]))
        rec.log(
            paths.on_map("aircraft", key),
            rr.GeoPoints(lat_lon=[[trace.lat_deg[i], trace.lon_deg[i]]], colors=cols[i]),
        )
        rec.log(paths.on_local("aircraft", key), rr.Points2D([local[i]], colors=cols[i]))
        if i > 0:
            rec.log(
                paths.on_local("tracks", key), rr.LineStrips2D([local[i - 1 : i + 1]], colors=cols[i - 1])
            )
        for quantity in paths.FLIGHT_SERIES:
            values = getattr(trace, quantity)
            if values is not None:
                rec.log(paths.series(quantity, key), rr.Scalars(values[i]))
        for term, values in trace.reward_terms.items():
            rec.log(paths.reward_term(term, key), rr.Scalars(values[i]))
        if i == 0 or trace.controller[i] != trace.controller[i - 1]:
            rec.log(paths.controller(key), rr.StateChange(state=str(trace.controller[i])))
        if i % map_track_every == 0 and i > 0:
            rec.log(
                paths.on_map("tracks", key),
                rr.GeoLineStrings(lat_lon=[np.c_[trace.lat_deg[: i + 1], trace.lon_deg[: i + 1]]]),
            )


def bench_columns_vs_rows(scenario: Scenario, trace: Episode, out: Path, repeats: int) -> dict[str, float]:
    """Time to log one episode and flush it to the file; the recorder's setup (scene, layout) is excluded."""
    columns_s, rows_s = [], []
    for r in range(repeats):
        with FlightRecorder(
            out / f"columns_{r}.rrd", recording_id=f"columns-{r}", scenario=scenario, offload=False
        ) as rec:
            rec.flush()
            t = time.perf_counter()
            rec.log_episode(0, trace)
            rec.flush()
            columns_s.append(time.perf_counter() - t)
        with FlightRecorder(
            out / f"rows_{r}.rrd", recording_id=f"rows-{r}", scenario=scenario, offload=False
        ) as rec:
            rec.flush()
            t = time.perf_counter()
            log_per_row(rec._writer.stream, paths.episode_key(0), trace, rec.frame)
            rec.flush()
            rows_s.append(time.perf_counter() - t)
    return {"columns_s": min(columns_s), "rows_s": min(rows_s), "ratio": min(rows_s) / min(columns_s)}


def bench_busy_machine(
    scenario: Scenario, episodes: int, repeats: int, busy: int, out: Path
) -> dict[str, float]:
    """Median wall time of K episodes bare, recorded by a child, and recorded in-process, with `busy`
    CPU-bound processes running beside them."""
    env = HeadingKinematicEnv(scenario)
    controller = BaselineController(scenario)
    fly(env, controller, 0)  # warm-up
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        times: dict[str, list[float]] = {"bare": [], "child": [], "in-process": []}
        for r in range(repeats):
            times["bare"].append(fly_bare(env, controller, episodes)[0])
            for way, offload in (("child", True), ("in-process", False)):
                path = out / f"busy{r}_{way}.rrd"
                wall = fly_recorded(
                    env, controller, episodes, path, scenario, offload=offload, step_by_step=False
                )[0]
                times[way].append(wall)
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()
    return {way: statistics.median(v) for way, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--jsbsim-decisions", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--counts",
        type=int,
        nargs=2,
        default=(5, 80),
        metavar=("LOW", "HIGH"),
        help="episode counts of the slope runs; a wider gap divides the machine's noise by more episodes",
    )
    parser.add_argument(
        "--busy", type=int, default=0, metavar="N", help="also run with N CPU-bound processes beside it"
    )
    parser.add_argument(
        "--core-series",
        action="store_true",
        help="record only the series every episode has (no action, bank, nearest detector, reward terms)",
    )
    args = parser.parse_args()
    global CORE_SERIES_ONLY
    CORE_SERIES_ONLY = args.core_series
    scenario = load_scenario("paper")
    choice = "offload" if placement.default_offload() else "log in-process"
    print(
        f"{placement.OFFLOAD_ENV}={os.environ.get(placement.OFFLOAD_ENV, 'auto')}: a file recorder made now "
        f"would {choice} (1-min load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        ep = bench_episodes(scenario, args.episodes, args.repeats, out)
        print(
            f"kinematic env, baseline controller: {ep['episodes']} episodes ({ep['decisions']} decisions) "
            f"fly in {ep['bare_s']:.3f} s; recorder overhead end to end, median of {args.repeats} "
            f"(range), target <= 5 %:"
        )
        for (offload, steps), overhead in ep["overhead"].items():
            lo, hi = ep["spread"][(offload, steps)]
            how = "step by step (episode().add_step)" if steps else "in one go (log_episode)"
            where = "offloaded to a child process" if offload else "in-process"
            print(
                f"  {where:28s} {how:34s} {100 * overhead:5.1f} % ({100 * lo:.1f} .. {100 * hi:.1f}); "
                f"close() {1e3 * ep['close_s'][(offload, steps)]:.1f} ms; "
                f"in recorder calls {100 * ep['in_calls'][(offload, steps)]:.1f} %, "
                f"the loop outside them {100 * ep['outside'][(offload, steps)]:+.1f} %"
            )
        counts = tuple(sorted(args.counts))
        for name, controller in (
            ("baseline controller", BaselineController(scenario)),
            ("policy-like controller (MLP 8-256-256-2 forward per decision)", PolicyLikeController(scenario)),
        ):
            for offload in (False, True):
                sl = bench_slope(scenario, controller, counts, args.repeats, out, offload=offload)
                where = "offloaded to a child process" if offload else "in-process"
                print(
                    f"kinematic env, {name}: bare episode {1e3 * sl['bare_episode_s']:.1f} ms; recorder "
                    f"{where} (log_episode), slope over {counts[0]} vs {counts[1]} episodes, median of "
                    f"{args.repeats}:\n"
                    f"  per episode {1e3 * sl['marginal_s']:.2f} ms = {100 * sl['marginal']:.1f} % of a bare "
                    f"episode (quartiles {100 * sl['marginal_iqr'][0]:.1f} .. "
                    f"{100 * sl['marginal_iqr'][1]:.1f} %; "
                    f"target <= 5 %); from the fastest of each run: {100 * sl['marginal_fastest']:.1f} %; "
                    f"fixed per recorder {1e3 * sl['fixed_s']:.1f} ms = "
                    f"{100 * sl['fixed']:.0f} % of one bare episode; end to end "
                    f"{100 * sl[f'overhead_{counts[0]}']:.1f} % at {counts[0]} episodes, "
                    f"{100 * sl[f'overhead_{counts[1]}']:.1f} % at {counts[1]}"
                )
        us = in_process_us_per_decision(scenario, args.episodes, out)
        per_decision_s, source = jsbsim_decision_s(scenario, args.jsbsim_decisions)
        print(
            f"JSBSim: {1e3 * per_decision_s:.1f} ms/decision ({source}); recorder in-process, step by step "
            f"{us:.1f} us/decision"
        )
        print(f"  recorder / episode wall time: {100 * us * 1e-6 / per_decision_s:.2f} % (target <= 5 %)")

        env = HeadingKinematicEnv(scenario)
        _, rows = fly(env, BaselineController(scenario), 0)
        trace = as_episode(rows)
        cr = bench_columns_vs_rows(scenario, trace, out, args.repeats)
        print(
            f"one {len(trace)}-decision episode: the recorder's columnar sends "
            f"{1e3 * cr['columns_s']:.1f} ms, "
            f"per-row rr.log {1e3 * cr['rows_s']:.1f} ms -> per-row is {cr['ratio']:.0f}x slower"
        )
        if args.busy:
            busy = bench_busy_machine(scenario, args.episodes, args.repeats, args.busy, out)
            print(
                f"with {args.busy} CPU-bound processes beside it: {args.episodes} episodes bare "
                f"{busy['bare']:.2f} s; recorded by a child {busy['child']:.2f} s "
                f"({100 * (busy['child'] / busy['bare'] - 1):+.0f} %), in-process {busy['in-process']:.2f} s "
                f"({100 * (busy['in-process'] / busy['bare'] - 1):+.0f} %)"
            )


if __name__ == "__main__":
    main()
