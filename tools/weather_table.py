"""A trained agent on the paper scenario and each bundled weather scenario, on both backends (docs/weather.md).

Prints a Markdown table: success, detection and failure rates, closest approach to the detector, decisions and
the mean aleatoric uncertainty u_a at (s, π(s)) per scenario and backend. The same seeds on both backends
(episode k resets with seed + k), so starts and randomised winds match.

    python tools/weather_table.py RUN [--kinematic-episodes 100] [--jsbsim-episodes 8] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flightuq.agent import load_agent
from flightuq.episodes.evaluation import evaluate_policy
from flightuq.registration import KINEMATIC_ID

SCENARIOS = ("paper", "paper-wind", "paper-wind-random", "paper-storm")
SEED = 20_000  # apart from the training seeds and the trainer's evaluation seeds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a training run folder")
    ap.add_argument("--kinematic-episodes", type=int, default=100)
    ap.add_argument("--jsbsim-episodes", type=int, default=8)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = ap.parse_args()
    agent = load_agent(args.run)
    rows = []
    print(
        "| scenario | backend | episodes | success | detected | failure | closest approach km (mean / min) "
        "| decisions | mean u_a |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for scenario in args.scenarios:
        for backend, episodes in (("vector", args.kinematic_episodes), ("jsbsim", args.jsbsim_episodes)):
            result = evaluate_policy(
                agent.act,
                KINEMATIC_ID,
                scenario,
                episodes,
                seed=SEED,
                backend=backend,
                uncertainty=agent.uncertainty,
            )
            rows.append({"scenario": scenario, "backend": backend, **result})
            closest = f"{result['mean_closest_approach_m'] / 1e3:.1f} / {result['min_closest_approach_m'] / 1e3:.1f}"
            print(
                f"| {scenario} | {'kinematic' if backend == 'vector' else 'JSBSim'} | {episodes} "
                f"| {result['success_rate']:.0%} | {result['detection_rate']:.0%} | {result['failure_rate']:.0%} "
                f"| {closest} | {result['mean_decisions']:.0f} | {result.get('mean_u_a') or float('nan'):.3g} |",
                flush=True,
            )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
