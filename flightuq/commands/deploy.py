"""`flightuq deploy RUN`: fly a trained run with and without the uncertainty monitor; tables, JSON, recording,
PNG."""

from __future__ import annotations

import argparse
import sys

from flightuq.commands import options
from flightuq.commands.types import COUNT, OUT_FOLDER, RUN_FOLDER, Number

HELP = "fly a trained agent behind its uncertainty monitor, compared with the agent alone"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.deployment.contingencies import CONTINGENCIES
    from flightuq.deployment.monitor import DEFAULT_THRESHOLD, WATCHED
    from flightuq.deployment.normalisation import METHODS

    p = sub.add_parser(
        "deploy",
        help=HELP,
        description="The policy flies while its normalised uncertainty at (s, pi(s)) stays under the threshold; "
        "above it a contingency takes over until the score falls under --release for --dwell decisions. The "
        "same starts are flown without the monitor. Writes deploy.json, deploy.md, deploy.rrd and figure2.png "
        "(the paper's Figure 2); RUN/normalisation.json is computed from the replay buffer on first use.",
    )
    p.add_argument("run", metavar="RUN", type=RUN_FOLDER, help="run folder written by `flightuq train`")
    p.add_argument(
        "--scenario",
        default=None,
        help="scenario to fly (default: the run's own; another one with the same observation size is the "
        "deployment case the monitor is for)",
    )
    options.add_backend_option(p)
    p.add_argument("--episodes", type=COUNT, default=10, help="starts to fly, each twice (default: 10)")
    options.add_seed_option(p, 0, "episode k is reset with seed + k")
    p.add_argument(
        "--channel",
        default="both",
        help=f"uncertainty to watch: {', '.join(WATCHED)} (both: the larger score; default: both, the paper's "
        "'restrict ... for all types of uncertainty')",
    )
    p.add_argument(
        "--normalise",
        default="z",
        help=f"score scale: {', '.join(METHODS)} (z: standard deviations over the buffer, the paper's default; "
        "gamma: CDF of a Gamma fit, 0-1; minmax: over the scenario's field, 0-1, the paper's Figure 2)",
    )
    defaults = ", ".join(f"{k} {v:g}" for k, v in DEFAULT_THRESHOLD.items())
    p.add_argument(
        "--threshold",
        type=Number(0.0, strict=True),
        default=None,
        help=f"engage above this score (default: {defaults})",
    )
    p.add_argument(
        "--release",
        type=Number(),
        default=None,
        help="return control below this score (default: half the threshold)",
    )
    p.add_argument(
        "--dwell", type=COUNT, default=3, help="decisions under --release before returning (default: 3)"
    )
    p.add_argument(
        "--contingency",
        default="descend-uncertainty",
        help=f"who flies while engaged: {', '.join(CONTINGENCIES)} (default: descend-uncertainty, the paper's)",
    )
    p.add_argument("--operator", action="store_true", help="print each switch the moment it happens")
    p.add_argument(
        "--out",
        type=OUT_FOLDER,
        default=None,
        help="output folder (default: RUN/deploy/<scenario>-<backend>-seed<seed>-<contingency>-<channel>-"
        "<normalise>-t<threshold>-r<release>-d<dwell>: another setting does not overwrite the last one's)",
    )
    options.add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.deploy import DeployOptions, deploy

    def operator(event) -> None:  # the live notification an operator display would subscribe to
        print(f"operator: {event.describe()}", file=sys.stderr, flush=True)

    deploy(
        DeployOptions(
            run=args.run,
            scenario=args.scenario,
            backend=args.backend,
            episodes=args.episodes,
            seed=args.seed,
            channel=args.channel,
            normalise=args.normalise,
            threshold=args.threshold,
            release=args.release,
            dwell=args.dwell,
            contingency=args.contingency,
            out=args.out,
            recording=options.recording_options(args),
            on_switch=[operator] if args.operator else [],
        )
    )
    return 0
