"""The demo's deployment step with each contingency: which one lets a small agent still reach the goal.

    .venv/bin/python tools/deploy_contingencies.py RUN [--episodes 3] [--scenario paper-north] [--seed 0]

For each registered contingency: the run deployed as the demo deploys it (z, threshold 1, both channels,
nothing recorded), and per contingency how many monitored flights reached the goal, their outcomes and the
switches in each (the policy alone flies the same starts). Output folders go to a temporary folder.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from flightuq.deployment.contingencies import CONTINGENCIES
from flightuq.workflows.common import RecordingOptions
from flightuq.workflows.deploy import DeployOptions, deploy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--scenario", default="paper-north")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{args.run} on {args.scenario}, {args.episodes} episodes from seed {args.seed}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in CONTINGENCIES:
            options = DeployOptions(
                run=args.run,
                scenario=args.scenario,
                episodes=args.episodes,
                contingency=name,
                seed=args.seed,
                out=Path(tmp) / name,
                recording=RecordingOptions(record=False),
            )
            result = deploy(options, say=lambda _line: None)
            alone = sum(e.outcome == "success" for e in result.policy_only)
            reached = sum(e.outcome == "success" for e in result.monitored)
            outcomes = ", ".join(str(e.outcome) for e in result.monitored)
            switches = ", ".join(str(len(e.switch_events())) for e in result.monitored)
            print(
                f"{name:20s} alone {alone}/{args.episodes}; monitored {reached}/{args.episodes} ({outcomes}); "
                f"switches per episode {switches}",
                flush=True,
            )


if __name__ == "__main__":
    main()
