"""Speed of the kinematic envs, as ratios measured in one run (the machine is shared and noisy).

Prints: single-env steps/s through `gymnasium.make` (floor 30 k/s), and its cost with numpy's scalar sin/cos
(what `ScalarOps` runs, the vector env's kernels) against libm's `math.sin`/`math.cos`; vector aircraft-steps/s at M = 1, 64, 1024,
4096 (floor 1 M/s at 4096); pyproj's own per-element cost of the geodesic calls one decision needs (one forward,
one inverse per detector) on the same arrays, and the ratio env-step / pyproj floor (goal <= 2). Then the same
for the weather scenarios at M = 1024 and 4096, where a turbulence zone adds one inverse geodesic per zone
to the floor (the zone's distance is a geodesic like the detector's); goal: within 1.5x that floor.

    python tools/bench_env.py [--seconds 1.0] [--weather-only]
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np

import flightuq  # noqa: F401
from flightuq.geodesy import WGS84
from flightuq.numeric import ScalarOps
from flightuq.registration import KINEMATIC_ID
from flightuq.scenario import load_scenario


def rate(fn, seconds: float) -> float:
    """Calls per second of fn(), best of 3 windows (the least disturbed by other load)."""
    best = 0.0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds / 3:
            fn()
            n += 1
        best = max(best, n / elapsed)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="time per measurement")
    ap.add_argument("--weather-only", action="store_true", help="only the weather scenarios' table")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    if not args.weather_only:
        still_air(args.seconds, rng)
    print()
    print("| scenario | M | aircraft-steps/s | env / pyproj floor (incl. zones) | goal <= 1.5 |")
    print("|---|---:|---:|---:|---|")
    for name in ("paper", "paper-wind", "paper-wind-random", "paper-storm"):
        for m in (1024, 4096):
            steps, ratio = vector_rate(name, m, args.seconds, rng)
            print(f"| {name} | {m} | {steps:,.0f} | {ratio:.2f} | {'ok' if ratio <= 1.5 else 'ABOVE'} |")


def vector_rate(name: str, m: int, seconds: float, rng: np.random.Generator) -> tuple[float, float]:
    """(aircraft-steps/s, ratio to the pyproj floor) of the vector env on scenario `name` with m aircraft.

    The env and the floor are timed in turns, three rounds, each keeping its best: a burst of load from
    another process then costs both alike instead of whichever ran during it."""
    scenario = load_scenario(name)
    geodesics = len(scenario.detectors) + len(scenario.turbulence_zones)  # inverse geodesics per aircraft
    venv = gym.make_vec(KINEMATIC_ID, num_envs=m, vectorization_mode="vector_entry_point", scenario=name)
    venv.reset(seed=0)
    actions = rng.uniform(-0.2, 0.2, (m, 1)).astype(np.float32)
    steps = geo = 0.0
    for _ in range(3):
        steps = max(steps, rate(lambda: venv.step(actions), seconds / 3) * m)
        geo = max(geo, geodesic_rate(m, geodesics, seconds / 3, rng))
    venv.close()
    return steps, geo / steps


def geodesic_rate(m: int, inverses: int, seconds: float, rng: np.random.Generator) -> float:
    """Aircraft per second pyproj alone handles, for one forward and `inverses` inverse geodesics each, at its
    cheapest: in place on fresh float64 copies (what flightuq.geodesy does)."""
    lo, la = 3.0 - 3.0 * rng.random(m), 0.5 - rng.random(m)
    az, dist = rng.uniform(-180, 180, m), np.full(m, 1000.0)
    dlon, dlat = np.full(m * inverses, 1.5), np.zeros(m * inverses)
    lo_d, la_d = np.repeat(lo, inverses), np.repeat(la, inverses)
    return (
        rate(
            lambda: (
                WGS84.fwd(lo.copy(), la.copy(), az.copy(), dist.copy(), inplace=True),
                WGS84.inv(lo_d.copy(), la_d.copy(), dlon.copy(), dlat.copy(), inplace=True),
            ),
            seconds,
        )
        * m
    )


def still_air(seconds: float, rng: np.random.Generator) -> None:
    """The paper scenario: the single env, and the vector env at several sizes against the pyproj floor."""
    args = argparse.Namespace(seconds=seconds)
    scenario = load_scenario("paper")
    n_det = len(scenario.detectors)

    env = gym.make(KINEMATIC_ID)
    env.reset(seed=0)
    action = np.zeros(1, np.float32)

    def single_step() -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    single = rate(single_step, args.seconds)
    lon, lat = 3.0 - 3.0 * rng.random(1), 0.5 - rng.random(1)
    scalar_geo = rate(
        lambda: (
            WGS84.fwd(float(lon[0]), float(lat[0]), -90.0, 1000.0),
            WGS84.inv(float(lon[0]), float(lat[0]), 1.5, 0.0),
        ),
        args.seconds,
    )
    print(
        f"single env via gymnasium.make: {single:,.0f} steps/s (floor 30,000: "
        f"{'ok' if single >= 30_000 else 'BELOW'}); its pyproj scalar calls alone: {scalar_geo:,.0f}/s, "
        f"env/pyproj time ratio {scalar_geo / single:.1f}"
    )
    sin_cos_cost(single_step, args.seconds)
    print()
    print("| M | aircraft-steps/s | ns per aircraft-step | pyproj floor ns | env / pyproj |")
    print("|---:|---:|---:|---:|---:|")
    for m in (1, 64, 1024, 4096):
        venv = gym.make_vec(KINEMATIC_ID, num_envs=m, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        actions = rng.uniform(-0.2, 0.2, (m, 1)).astype(np.float32)
        steps = rate(lambda venv=venv, actions=actions: venv.step(actions), args.seconds) * m
        # The geodesics one decision needs for m aircraft: one forward, and one inverse per detector (the goal
        # distance along a parallel is closed form).
        geo = geodesic_rate(m, n_det, args.seconds, rng)
        print(f"| {m} | {steps:,.0f} | {1e9 / steps:,.0f} | {1e9 / geo:,.0f} | {geo / steps:.2f} |")
        venv.close()


def sin_cos_cost(single_step, seconds: float) -> None:
    """The single env's step with ScalarOps' numpy sin/cos and with math's in their place, in turns (three
    rounds, each keeping its best)."""
    kernels = {"numpy": (ScalarOps.sin, ScalarOps.cos), "math": (math.sin, math.cos)}
    best = dict.fromkeys(kernels, 0.0)
    try:
        for _ in range(3):
            for name, (sin, cos) in kernels.items():
                ScalarOps.sin, ScalarOps.cos = staticmethod(sin), staticmethod(cos)
                best[name] = max(best[name], rate(single_step, seconds / 3))
    finally:
        ScalarOps.sin, ScalarOps.cos = (staticmethod(f) for f in kernels["numpy"])
    print(
        f"single env step: {1e6 / best['numpy']:.1f} us with numpy's sin/cos (ScalarOps), "
        f"{1e6 / best['math']:.1f} us with math's: ratio {best['math'] / best['numpy']:.2f}"
    )


if __name__ == "__main__":
    main()
