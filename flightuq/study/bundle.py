"""A run folder as bytes and back: how `--runs-on ray` ships a run between the driver and a worker.

A bundle is an uncompressed tar (checkpoints and buffers are compressed already) of some of a folder's
files plus a manifest of every file the folder holds. `install` writes each file atomically, buffers before
the checkpoints and the model that name them, then removes the checkpoint files the manifest no longer
lists, so the driver's folder is a valid run folder at every moment.
"""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

from flightuq.fileio import atomic_write
from flightuq.run_files import MODEL_FILE

MANIFEST = ".bundle-manifest.json"
# Folders whose files a newer bundle may have dropped (the trainer keeps only the newest checkpoints).
PRUNED = ("checkpoints",)

Stamp = dict[str, tuple[int, int]]  # relative path -> (size, mtime_ns)


def stamps(folder: Path) -> Stamp:
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }


def pack(folder: Path, since: Stamp | None = None) -> tuple[bytes, Stamp]:
    """(bundle of the files new or changed since `since` (all when None), the folder's stamps now)."""
    now = stamps(folder)
    changed = [rel for rel, st in now.items() if since is None or since.get(rel) != st]
    out = io.BytesIO()
    with tarfile.open(fileobj=out, mode="w") as tar:
        manifest = json.dumps(sorted(now)).encode()
        info = tarfile.TarInfo(MANIFEST)
        info.size = len(manifest)
        tar.addfile(info, io.BytesIO(manifest))
        for rel in changed:
            tar.add(folder / rel, arcname=rel, recursive=False)
    return out.getvalue(), now


def install(data: bytes, folder: Path) -> list[str]:
    """Write a bundle's files into `folder` (module docstring); returns the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
        members = {m.name: m for m in tar.getmembers() if m.isfile()}
        manifest = json.loads(tar.extractfile(members.pop(MANIFEST)).read())  # type: ignore[union-attr]
        for name in sorted(members, key=_order):
            target = _inside(folder, name)
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(target, tar.extractfile(members[name]).read())  # type: ignore[union-attr]
    listed = set(manifest)
    for sub in PRUNED:
        for p in (folder / sub).glob("*"):
            if p.is_file() and str(p.relative_to(folder)) not in listed:
                p.unlink()
    return sorted(members)


def _order(name: str) -> tuple[int, str]:
    """Checkpoints and the model after everything else: a file naming a step comes after its buffer."""
    base = Path(name).name
    return (1 if base.startswith("step_") or base == MODEL_FILE else 0, name)


def _inside(folder: Path, name: str) -> Path:
    target = (folder / name).resolve()
    if not target.is_relative_to(folder.resolve()):
        raise ValueError(f"bundle member {name!r} is outside the run folder")
    return target
