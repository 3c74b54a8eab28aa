"""Speed of the JSBSim backend, as ratios measured in the same run.

For each supported aircraft (its bundled scenario):
- env: decisions/s of `flightuq/HeadingJSBSim-v0` (`env.step` with a weaving action);
- raw: a bare `fdm.run()` loop over the same simulated seconds, same aircraft, same autopilot system
  (the FDM of a `JSBSimDynamics`, stepped directly); the ratio env / raw per decision is the cost of
  everything flightuq adds around JSBSim (goal <= 1.10);
- reset: `env.reset()` time (IC, engine start, trim);
- kinematic: decisions/s of `flightuq/HeadingKinematic-v0` on the same scenario, and its speed ratio.
Each figure is the best of `--repeats` interleaved runs (the machine is shared; the minimum is the
least disturbed).

    python tools/bench_jsbsim.py [--decisions 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import flightuq  # noqa: F401 (registers the ids)
from flightuq.dynamics.aircraft import BUNDLED_SCENARIO, SUPPORTED_AIRCRAFT
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID
from flightuq.scenario import load_scenario


def weave(k: int) -> np.ndarray:
    return np.array([0.9 if (k // 3) % 2 else -0.9], dtype=np.float32)


def time_env_steps(env: gym.Env, decisions: int, seed: int) -> float:
    """Seconds per decision of env.step (resets when an episode ends are not counted)."""
    env.reset(seed=seed)
    spent = 0.0
    for k in range(decisions):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(weave(k))
        spent += time.perf_counter() - t0
        if terminated or truncated:
            env.reset(seed=seed + k + 1)
    return spent / decisions


def time_raw_loop(env: gym.Env, decisions: int, seed: int) -> float:
    """Seconds per decision of a bare fdm.run() loop on the env's own FDM (same aircraft and systems)."""
    env.reset(seed=seed)
    dyn = env.unwrapped.dynamics
    fdm, frames = dyn.fdm, dyn.frames_per_decision
    run = fdm.run
    t0 = time.perf_counter()
    for k in range(decisions):
        fdm["flightuq/ap/heading-target-deg"] = dyn.target_heading_deg + 18.0 * weave(k)[0]
        for _ in range(frames):
            run()
    return (time.perf_counter() - t0) / decisions


def time_resets(env: gym.Env, resets: int, seed: int) -> float:
    t0 = time.perf_counter()
    for k in range(resets):
        env.reset(seed=seed + k)
    return (time.perf_counter() - t0) / resets


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(
        f"{'aircraft':>8} {'frames/dec':>10} {'env dec/s':>9} {'raw dec/s':>9} {'env/raw':>7} "
        f"{'reset ms':>8} {'kin dec/s':>9} {'kin/jsbsim':>10}"
    )
    for model in SUPPORTED_AIRCRAFT:
        scenario = load_scenario(BUNDLED_SCENARIO[model])
        jsb = gym.make(JSBSIM_ID, scenario=scenario)
        kin = gym.make(KINEMATIC_ID, scenario=scenario)
        env_s, raw_s, reset_s, kin_s = [], [], [], []
        for r in range(args.repeats):
            env_s.append(time_env_steps(jsb, args.decisions, seed=r))
            raw_s.append(time_raw_loop(jsb, args.decisions, seed=r))
            reset_s.append(time_resets(jsb, 10, seed=100 + 10 * r))
            kin_s.append(time_env_steps(kin, 20 * args.decisions, seed=r))
        env_t, raw_t, reset_t, kin_t = min(env_s), min(raw_s), min(reset_s), min(kin_s)
        frames = jsb.unwrapped.dynamics.frames_per_decision
        print(
            f"{model:>8} {frames:>10} {1 / env_t:9.1f} {1 / raw_t:9.1f} {env_t / raw_t:7.3f} "
            f"{1000 * reset_t:8.2f} {1 / kin_t:9.0f} {env_t / kin_t:10.0f}"
        )


if __name__ == "__main__":
    main()
