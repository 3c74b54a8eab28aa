"""`--init-from RUN`: the run a training run starts from, read and checked against the new run.

The parent is RUN's final model, else its newest readable checkpoint (said). Its weights fit when it observes
and acts as the new run's env does (the same observation names where both have them) and its networks have
the same shape (ensemble size, hidden sizes); `flightuq train` takes the shape from the parent unless
--ensemble or --hidden is given (`agent.options`). The new run records the parent in parent.json.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from flightuq.agent.checkpoint import final_or_newest
from flightuq.agent.config import TrainConfig
from flightuq.errors import ConfigError


@dataclasses.dataclass
class Parent:
    """The run an --init-from starts from: its model file, buffer file, tensors and metadata."""

    model: Path
    buffer: Path
    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]

    def misfit(
        self, obs_dim: int, act_dim: int, observation_names: list[str] | None, config: TrainConfig
    ) -> str | None:
        """Why the parent's weights do not fit this run (None: they do)."""
        meta = self.meta
        if (meta["obs_dim"], meta["act_dim"]) != (obs_dim, act_dim):
            return (
                f"its policy observes {meta['obs_dim']} values and sets {meta['act_dim']} actions; this run's "
                f"env ({config.env_id}, scenario {config.scenario}) has {obs_dim} and {act_dim}"
            )
        theirs = meta.get("observation_names")
        if theirs is not None and observation_names is not None and theirs != observation_names:
            first = next(i for i, (a, b) in enumerate(zip(theirs, observation_names, strict=True)) if a != b)
            return (
                f"its observation {first} is {theirs[first]!r}, this run's scenario observes "
                f"{observation_names[first]!r} there"
            )
        saved = TrainConfig.from_dict(meta["config"]).agent
        mine = config.agent
        if (saved.ensemble_size, tuple(saved.hidden_sizes)) != (mine.ensemble_size, tuple(mine.hidden_sizes)):
            return (
                f"its networks are {saved.ensemble_size} critics of hidden {list(saved.hidden_sizes)}, this run's "
                f"{mine.ensemble_size} of {list(mine.hidden_sizes)} (--ensemble, --hidden)"
            )
        if config.init_optimiser and saved.autotune_entropy != mine.autotune_entropy:
            return (
                "--init-optimiser: one of the two runs tunes the entropy coefficient and the other does not"
            )
        return None

    def record(self, config: TrainConfig, transitions_carried: int) -> dict[str, Any]:
        """parent.json: which files the run started from, with their hashes."""
        return {
            "run": str(config.init_from),
            "model": str(self.model),
            "model_sha256": sha256(self.model),
            "step": self.meta["step"],
            "buffer": str(self.buffer) if config.init_buffer else None,
            "buffer_sha256": sha256(self.buffer) if config.init_buffer else None,
            "transitions_carried": transitions_carried,
            "optimiser": "carried" if config.init_optimiser else "fresh",
        }


def read_parent(run: Path, say: Callable[[str], None]) -> Parent:
    """The parent of --init-from RUN (its final model, else its newest checkpoint); ConfigError naming it."""
    from flightuq.arguments import not_a_folder

    if not run.is_dir():
        raise ConfigError(f"--init-from {run}: {not_a_folder(run)}")
    try:
        model, buffer, tensors, meta = final_or_newest(run, say, "--init-from")
    except ConfigError as e:
        message = str(e)
        raise ConfigError(
            message if message.startswith("--init-from") else f"--init-from {message}"
        ) from None
    missing = [k for k in ("obs_dim", "act_dim", "config", "step") if k not in meta]
    if missing:
        raise ConfigError(
            f"--init-from {run}: {model.name} has no {missing[0]} (not a flightuq training run)"
        )
    return Parent(model, buffer, tensors, meta)


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
