"""Checkpoint files: tensors and metadata read back from one opening, the metadata alone, and files that are
not checkpoints as one ConfigError line naming the file."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.numpy import save as save_numpy

from flightuq.agent.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from flightuq.errors import ConfigError


@pytest.fixture
def checkpoint(tmp_path):
    path = tmp_path / "model.safetensors"
    tensors = {"w": torch.arange(6.0).reshape(3, 2), "steps": torch.tensor([7], dtype=torch.int64)}
    save_checkpoint(path, tensors, {"step": 1200, "config": {"ensemble_size": 3}})
    return path, tensors


def test_tensors_and_metadata_read_back_as_torch_or_numpy(checkpoint):
    path, tensors = checkpoint
    loaded, meta = load_checkpoint(path)
    assert meta == {"step": 1200, "config": {"ensemble_size": 3}}
    assert set(loaded) == set(tensors) and all(torch.equal(loaded[k], tensors[k]) for k in tensors)
    arrays, meta_np = load_checkpoint(path, arrays="numpy")
    assert meta_np == meta and isinstance(arrays["w"], np.ndarray)
    np.testing.assert_array_equal(arrays["w"], tensors["w"].numpy())
    assert read_metadata(path) == meta


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"not a checkpoint", "SafetensorError"),
        (save_numpy({"w": np.zeros(2)}), "TypeError"),  # a safetensors file without metadata
        (save_numpy({"w": np.zeros(2)}, metadata={"other": "{}"}), "KeyError"),
        (save_numpy({"w": np.zeros(2)}, metadata={"flightuq": "{torn"}), "JSONDecodeError"),
        (None, "FileNotFoundError"),
    ],
)
def test_a_file_that_is_not_a_flightuq_checkpoint_is_one_line(tmp_path, content, why):
    path = tmp_path / "model.safetensors"
    if content is not None:
        path.write_bytes(content)
    for read in (load_checkpoint, read_metadata):
        with pytest.raises(ConfigError, match=f"^{path}: not a readable flightuq checkpoint \\({why}"):
            read(path)


def test_an_unknown_array_kind_is_refused(checkpoint):
    with pytest.raises(ValueError, match="arrays 'jax': must be one of torch, numpy"):
        load_checkpoint(checkpoint[0], arrays="jax")
