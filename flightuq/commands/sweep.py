"""`flightuq sweep CONFIG.toml`: train a grid of runs into one sweep folder, on a local pool or on Ray."""

from __future__ import annotations

import argparse

from flightuq.commands.types import COUNT, IN_FILE, OUT_FOLDER, Number
from flightuq.workflows.sweep import BACKENDS

HELP = "train a grid of runs (train options x seeds x scenarios) into one folder"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help=HELP,
        description="Train every run of a sweep config (TOML: [train] options, [grid] lists, [[group]]s; "
        "see docs/study.md) into one sweep folder. Keys are the config's field names (total_steps, "
        "ensemble_size, lambda_e, seed, scenario, ...; `flightuq train --help` names each field's option), "
        "not the option flags. Runs already done are skipped, interrupted ones resume "
        "from their checkpoints, a failed run is reported and the others go on.",
    )
    p.add_argument("config", metavar="CONFIG", type=IN_FILE, help="sweep config (.toml)")
    p.add_argument("--out", type=OUT_FOLDER, default=None, help="sweep folder (default: runs/sweep-<name>)")
    add_backend_options(p)
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=run)


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """--backend, --workers, --address, --cpus-per-run (sweep and reproduce)."""
    p.add_argument(
        "--backend", choices=BACKENDS, default="local", help="local process pool or Ray (default: local)"
    )
    p.add_argument(
        "--workers", type=COUNT, default=None, help="runs at a time locally (default: this machine's cores)"
    )
    p.add_argument(
        "--address", default=None, help="Ray: address of an existing cluster (default: a local instance)"
    )
    p.add_argument(
        "--cpus-per-run",
        type=Number(0.0, strict=True),
        default=1.0,
        help="Ray: CPUs each run reserves (default: 1)",
    )


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.sweep import SweepOptions, sweep

    result = sweep(
        SweepOptions(
            config=args.config,
            out=args.out,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            cpus_per_run=args.cpus_per_run,
            progress=args.progress,
        )
    )
    return 1 if result.failed else 0
