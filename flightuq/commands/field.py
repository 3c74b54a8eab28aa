"""`flightuq field RUN`: a run's uncertainty field (mean over headings) as .npz, PNG heatmap and recording."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "a run's heading-averaged uncertainty field: .npz, PNG heatmap, recording"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import FieldOptions

    p = sub.add_parser("field", help=HELP)
    add_options(p, FieldOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.field import field_command
    from flightuq.workflows.options import FieldOptions

    field_command(options_from(args, FieldOptions))
    return 0
