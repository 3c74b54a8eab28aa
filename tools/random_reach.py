"""How often does a random policy reach the goal? The exploration study's ladder (scenarios/sparse-*.toml).

Flies N episodes per scenario with uniform random actions in [-1, 1] (a fresh draw every decision, what the
trainer does for its first `learning_starts` steps) on the kinematic vector env, and prints per scenario the
success, detection and truncation rates (success with a 95 % Wilson interval), the mean decisions per
episode, and how many successes the trainer's 2 000 random warm-up steps should hold on average (the only
reward signal an agent on a sparse rung has before its policy learns anything). The figures go into the
scenario files' comments.

    python tools/random_reach.py [--episodes 200] [--seed 0] [SCENARIO ...]   (default: the three rungs)
"""

from __future__ import annotations

import argparse
import math

from flightuq.study.random_reach import random_reach

LADDER = ("sparse-0.5", "sparse-1", "sparse-2", "sparse-3")
WARM_UP_STEPS = 2_000  # AgentConfig.learning_starts' default


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial rate (sound at 0 and n, unlike the normal one)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def reach(scenario: str, episodes: int, seed: int) -> dict[str, float]:
    r = random_reach(scenario, episodes, seed)
    n_success = round(r["success"] * episodes)
    low, high = wilson(n_success, episodes)
    per_decision = n_success / (r["mean_decisions"] * episodes)
    return {**r, "success_low": low, "success_high": high, "warm_up_successes": per_decision * WARM_UP_STEPS}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="*", default=list(LADDER))
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    print(
        "| scenario | success (95 % CI) | detected | truncated | decisions/episode | successes in 2 k warm-up steps |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name in args.scenarios:
        r = reach(name, args.episodes, args.seed)
        print(
            f"| {name} | {100 * r['success']:.1f} % ({100 * r['success_low']:.1f}-{100 * r['success_high']:.1f}) "
            f"| {100 * r['detected']:.1f} % | {100 * r['truncated']:.1f} % | {r['mean_decisions']:.0f} "
            f"| {r['warm_up_successes']:.2f} |"
        )


if __name__ == "__main__":
    main()
