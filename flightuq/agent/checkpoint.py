"""Checkpoints: one safetensors file holding every tensor plus JSON metadata in its header.

One file per checkpoint keeps tensors and metadata consistent; it is written to a temp file in the same
folder, fsynced, then renamed over the destination (atomic on POSIX), so a kill at any moment leaves either
the previous file or the new one. Loading never executes code (safetensors holds raw tensors only). A
checkpoint reads as torch tensors or, for inference without torch (`agent.numpy_networks`), numpy arrays:
torch is imported only by what needs it.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from safetensors import SafetensorError, safe_open

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.run_files import BUFFER_FILE, CHECKPOINT_DIR, MODEL_FILE

_META_KEY = "flightuq"
T = TypeVar("T")
FRAMEWORKS = {"torch": "pt", "numpy": "numpy"}  # load_checkpoint's `arrays` -> safetensors' framework
ARRAY_KINDS = tuple(FRAMEWORKS)

if TYPE_CHECKING:
    import torch


def save_checkpoint(path: str | Path, tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> None:
    """Write tensors and JSON-able metadata to `path` atomically."""
    from safetensors.torch import save as save_bytes

    data = save_bytes(
        {k: v.contiguous() for k, v in tensors.items()}, metadata={_META_KEY: json.dumps(metadata)}
    )
    atomic_write(path, data)


def load_checkpoint(path: str | Path, arrays: str = "torch") -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint written by `save_checkpoint`: (tensors on CPU, metadata); with arrays="numpy" the
    tensors are numpy arrays (no torch import). Tensors and metadata come from one opening of the file."""
    if arrays not in FRAMEWORKS:
        raise ValueError(f"arrays {arrays!r}: must be one of {', '.join(ARRAY_KINDS)}")
    with _opened(path, FRAMEWORKS[arrays]) as f:
        names = f.keys()
        return {name: f.get_tensor(name) for name in names}, _metadata(f)


def read_metadata(path: str | Path) -> dict[str, Any]:
    """A checkpoint's metadata (its step, config, ...) without reading its tensors."""
    with _opened(path, "numpy") as f:
        return _metadata(f)


@contextlib.contextmanager
def _opened(path: str | Path, framework: str) -> Iterator[Any]:
    """`safe_open(path)`; a file that is missing or not a flightuq checkpoint is one ConfigError line."""
    try:
        with safe_open(path, framework=framework) as f:
            yield f
    except (OSError, SafetensorError, KeyError, TypeError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable flightuq checkpoint ({type(e).__name__}: {e})") from None


def _metadata(f: Any) -> dict[str, Any]:
    return json.loads(f.metadata()[_META_KEY])  # no metadata: None[...] is a TypeError


def checkpoint_file(run_dir: Path, step: int) -> Path:
    return run_dir / CHECKPOINT_DIR / f"step_{step:010d}.safetensors"


def buffer_file(run_dir: Path, step: int) -> Path:
    return run_dir / CHECKPOINT_DIR / f"buffer_{step:010d}.npz"


def checkpoint_paths(run_dir: Path) -> list[tuple[int, Path, Path]]:
    """(step, checkpoint, buffer) of every complete checkpoint in a run, newest first."""
    found = []
    for p in (run_dir / CHECKPOINT_DIR).glob("step_*.safetensors"):
        step = int(p.stem.split("_")[1])
        buf = buffer_file(run_dir, step)
        if buf.is_file():
            found.append((step, p, buf))
    return sorted(found, reverse=True)


def newest_readable(
    run_dir: Path, read: Callable[[int, Path, Path], T], say: Callable[[str], None], option: str
) -> T:
    """`read(step, checkpoint, buffer)` of the newest checkpoint it reads without a ConfigError; says one line
    for each newer one skipped. Raises ConfigError naming `option` and the run if none is readable."""
    skipped = []
    for step, ckpt, buf in checkpoint_paths(run_dir):
        try:
            return read(step, ckpt, buf)
        except ConfigError as e:
            say(f"skipped checkpoint {ckpt.name}: {e}")
            skipped.append(ckpt.name)
    what = f"none of {', '.join(skipped)} is readable" if skipped else "none found"
    raise ConfigError(f"{option} {run_dir}: no usable checkpoint in {run_dir / CHECKPOINT_DIR} ({what})")


def final_or_newest(
    run_dir: Path, say: Callable[[str], None], option: str = "run", arrays: str = "torch"
) -> tuple[Path, Path, dict[str, Any], dict[str, Any]]:
    """(model file, buffer file, tensors, metadata) of a run: its final model, or its newest readable
    checkpoint if training did not finish (said, never silent). ConfigError naming the folder otherwise.
    `arrays` as in `load_checkpoint`."""
    if (run_dir / MODEL_FILE).is_file() and (run_dir / BUFFER_FILE).is_file():
        model, buffer = run_dir / MODEL_FILE, run_dir / BUFFER_FILE
        return model, buffer, *load_checkpoint(model, arrays)
    if not checkpoint_paths(run_dir):
        raise ConfigError(f"{run_dir}: not a flightuq run folder (no {MODEL_FILE} and no checkpoints)")
    model, buffer, tensors, meta = newest_readable(
        run_dir, lambda _, ckpt, buf: (ckpt, buf, *load_checkpoint(ckpt, arrays)), say, option
    )
    missing = MODEL_FILE if not (run_dir / MODEL_FILE).is_file() else BUFFER_FILE
    say(
        f"{run_dir}: no {missing} (training did not finish); using checkpoint "
        f"{model.relative_to(run_dir)} (step {meta['step']})"
    )
    return model, buffer, tensors, meta
