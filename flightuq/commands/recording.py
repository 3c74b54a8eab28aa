"""`flightuq recording repair FILE [--out OUT]` completes the `.partial.rrd` a killed run left;
`recording verify FILE` checks a recording with `rerun rrd verify`."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightuq.arguments import IN_FILE, OUT_FILE

HELP = "repair or verify a Rerun recording (.rrd)"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recording", help=HELP)
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    fix = actions.add_parser(
        "repair", help="complete the <name>.partial.rrd a killed run left (written to <name>.rrd)"
    )
    fix.add_argument(
        "file",
        metavar="FILE",
        type=IN_FILE,
        help="the recording to complete, e.g. runs/.../episodes.partial.rrd",
    )
    fix.add_argument(
        "--out",
        type=OUT_FILE,
        help="where to write it (default: the name without .partial; never overwritten)",
    )
    fix.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    fix.set_defaults(func=_repair)
    check = actions.add_parser("verify", help="check that a recording is complete and readable")
    check.add_argument("file", metavar="FILE", type=IN_FILE, help="the .rrd to check")
    check.set_defaults(func=_verify)


def _repair(args: argparse.Namespace) -> int:
    from flightuq.recording import has_footer, repair  # rerun: ~0.4 s, only for the command itself
    from flightuq.recording.transport.files import check_recording

    src = check_recording(args.file)
    if args.out is None and has_footer(src) and not src.stem.endswith(".partial"):
        print(f"{src}: complete already, nothing to repair (give --out to write a compacted copy)")
        return 0
    out = repair(src, args.out, overwrite=args.force)
    print(f"repaired {src} -> {out}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    from flightuq.recording import has_footer, verify
    from flightuq.recording.transport.files import check_recording

    src = check_recording(args.file)
    ok, output = verify(src)
    if ok:
        print(f"{src}: ok")
        return 0
    # `rerun rrd verify` prints one line per problem, prefixed by the quoted path, then a count.
    problems = [
        line.split(": ", 1)[-1].strip()
        for line in output.splitlines()
        if line.startswith(("Error", '"', "'")) and not line.startswith("Error: Verification failed")
    ]
    # Only a recording cut short (no footer) can be completed, and only if some of it is whole: `repair`
    # is advised only where a trial repair (into a temporary folder) recovers something.
    cut_short = not has_footer(src) and any("footer" in p.lower() for p in problems)
    hint = ""
    if cut_short:
        hint = (
            f"; `flightuq recording repair {src}` completes it"
            if _repairable(src)
            else "; it was cut short before any part of it was complete, so `repair` cannot recover it"
        )
    print(f"{src}: not valid: {'; '.join(problems) or 'rerun rrd verify failed'}{hint}")
    return 1


def _repairable(src: Path) -> bool:
    """Whether `repair` recovers a recording from `src` (tried into a temporary folder)."""
    import tempfile

    from flightuq.errors import ConfigError
    from flightuq.recording import repair

    with tempfile.TemporaryDirectory(prefix="flightuq-verify-") as folder:
        try:
            repair(src, Path(folder) / "trial.rrd")
        except ConfigError:
            return False
    return True
