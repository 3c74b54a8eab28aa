"""`flightuq recording repair FILE [--out OUT]` completes the `.partial.rrd` a killed run left;
`recording verify FILE` checks a recording with `rerun rrd verify`."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightuq.recording import has_footer, repair, verify
from flightuq.recording.transport.files import check_recording


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recording", help="repair or verify a Rerun recording (.rrd)")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    fix = actions.add_parser(
        "repair", help="complete the <name>.partial.rrd a killed run left (written to <name>.rrd)"
    )
    fix.add_argument("file", type=Path, help="the recording to complete, e.g. runs/.../episodes.partial.rrd")
    fix.add_argument(
        "--out", type=Path, help="where to write it (default: the name without .partial; never overwritten)"
    )
    fix.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    fix.set_defaults(func=_repair)
    check = actions.add_parser("verify", help="check that a recording is complete and readable")
    check.add_argument("file", type=Path, help="the .rrd to check")
    check.set_defaults(func=_verify)


def _repair(args: argparse.Namespace) -> int:
    src = check_recording(args.file)
    if args.out is None and has_footer(src) and not src.stem.endswith(".partial"):
        print(f"{src}: complete already, nothing to repair (give --out to write a compacted copy)")
        return 0
    out = repair(src, args.out, overwrite=args.force)
    print(f"repaired {src} -> {out}")
    return 0


def _verify(args: argparse.Namespace) -> int:
    src = check_recording(args.file)
    ok, output = verify(src)
    if ok:
        print(f"{src}: ok")
        return 0
    # `rerun rrd verify` prints one line per problem, prefixed by the quoted path, then a count.
    problems = [
        line.split(": ", 1)[-1].strip()
        for line in output.splitlines()
        if line.strip() and not line.startswith("Error: Verification failed")
    ]
    hint = "" if has_footer(src) else f"; `flightuq recording repair {src}` completes it"
    print(f"{src}: not valid: {'; '.join(problems) or 'rerun rrd verify failed'}{hint}")
    return 1
