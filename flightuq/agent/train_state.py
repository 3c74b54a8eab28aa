"""Writing a run's state: a checkpoint (its replay buffer, then the checkpoint file that names its step),
the older checkpoints beyond `keep_checkpoints` removed, and the final model.

The buffer goes first: a kill between the two leaves an unpaired buffer file, which `checkpoint_paths`
ignores. A write that fails (a full disk) leaves no new file behind: atomic writes remove their temporary
file, and the unpaired buffer of a checkpoint that failed is removed too, so the run folder holds its last
good checkpoint and nothing else new, and `--resume` continues from it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import buffer_file, checkpoint_file, checkpoint_paths, save_checkpoint
from flightuq.run_files import BUFFER_FILE, MODEL_FILE


def write_checkpoint(
    out: Path,
    step: int,
    buffer: ReplayBuffer,
    state: tuple[dict[str, torch.Tensor], dict[str, Any]],
    keep: int,
) -> Path:
    """The checkpoint of `step` (module docstring); returns its path."""
    buf, path = buffer_file(out, step), checkpoint_file(out, step)
    buffer.save(buf)
    try:
        save_checkpoint(path, *state)
    except BaseException:
        if not path.exists():  # the same step checkpointed before pairs with the buffer just replaced
            buf.unlink(missing_ok=True)
        raise
    for _, old_ckpt, old_buf in checkpoint_paths(out)[keep:]:
        old_ckpt.unlink(missing_ok=True)
        old_buf.unlink(missing_ok=True)
    return path


def write_final(
    out: Path, buffer: ReplayBuffer, state: tuple[dict[str, torch.Tensor], dict[str, Any]]
) -> None:
    """The final model and its buffer."""
    buffer.save(out / BUFFER_FILE)
    save_checkpoint(out / MODEL_FILE, *state)


def last_good(out: Path) -> str:
    """The newest complete checkpoint, as the messages name it."""
    found = checkpoint_paths(out)
    return str(found[0][1]) if found else "none (no checkpoint was written yet)"
