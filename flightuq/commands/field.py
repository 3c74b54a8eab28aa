"""`flightuq field RUN`: a run's uncertainty field (mean over headings) as .npz, PNG heatmap and recording."""

from __future__ import annotations

import argparse
import math
import re

from flightuq.commands import options
from flightuq.commands.types import OUT_FOLDER, RUN_FOLDER
from flightuq.errors import ConfigError

_GRID = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")


HELP = "a run's heading-averaged uncertainty field: .npz, PNG heatmap, recording"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.field import FIELD_CHANNELS, NORMALISATIONS

    p = sub.add_parser("field", help=HELP)
    p.add_argument("run", metavar="RUN", type=RUN_FOLDER, help="training run folder (`flightuq train --out`)")
    p.add_argument("--channel", default="both", help=f"{'|'.join(FIELD_CHANNELS)} (default: both)")
    p.add_argument("--grid", default="200x200", help="NLATxNLON grid points (default: 200x200)")
    p.add_argument("--headings", default="36", help="headings averaged per point (default: 36)")
    p.add_argument(
        "--bounds",
        default=None,
        metavar="LAT0,LAT1,LON0,LON1",
        help="area in degrees, e.g. --bounds=-1,1,-0.5,3.5 (with '=' when LAT0 is negative); default: the "
        "scenario's start, detectors and goal line with a 0.5 deg margin",
    )
    p.add_argument(
        "--normalise",
        default="none",
        help=f"{'|'.join(NORMALISATIONS)}: the score shown (minmax: 0-1 over this field; z, gamma: over the "
        "run's replay buffer, RUN/normalisation.json, as `flightuq deploy`; default: none, raw u)",
    )
    p.add_argument("--scenario", default=None, help="bundled name or .toml path (default: the run's own)")
    p.add_argument("--out", type=OUT_FOLDER, default=None, help="output folder (default: runs/field-<time>)")
    options.add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.field import FieldOptions, field_command

    field_command(
        FieldOptions(
            run=args.run,
            channel=args.channel,
            grid=parse_grid(args.grid),
            headings=parse_count(args.headings, "--headings"),
            bounds=None if args.bounds is None else parse_bounds(args.bounds),
            normalise=args.normalise,
            scenario=args.scenario,
            out=args.out,
            recording=options.recording_options(args),
        )
    )
    return 0


def parse_grid(text: str) -> tuple[int, int]:
    """ "200x200" -> (200, 200): NLATxNLON."""
    match = _GRID.fullmatch(text)
    if match is None:
        raise ConfigError(f"--grid {text}: must be NLATxNLON with two positive integers, e.g. 200x200")
    return int(match[1]), int(match[2])


def parse_count(text: str, option: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"{option} {text}: must be a positive integer") from None


def parse_bounds(text: str) -> tuple[float, float, float, float]:
    """ "-1,1,-0.5,3.5" -> (lat0, lat1, lon0, lon1) in degrees (ranges checked by the workflow)."""
    parts = text.split(",")
    allowed = "must be LAT0,LAT1,LON0,LON1: four numbers in degrees, e.g. -1,1,-0.5,3.5"
    if len(parts) != 4:
        raise ConfigError(f"--bounds {text}: {allowed}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--bounds {text}: {allowed}") from None
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--bounds {text}: {allowed}")
    return values  # type: ignore[return-value]
