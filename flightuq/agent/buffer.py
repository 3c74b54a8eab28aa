"""Replay buffer: preallocated numpy arrays used as a ring; memory stays at the arrays' size.

Actions are stored in the agent's normalised space [-1, 1]^act_dim. `save` writes one .npz atomically
(temp file in the same folder, then os.replace); `load` reads it without pickle.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_open

_FIELDS = ("observations", "actions", "rewards", "next_observations", "terminated")


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        # np.empty: pages are only touched as transitions arrive, so a 1 M buffer costs what it holds.
        self.observations = np.empty((capacity, obs_dim), dtype=np.float32)
        self.actions = np.empty((capacity, act_dim), dtype=np.float32)
        self.rewards = np.empty((capacity,), dtype=np.float32)
        self.next_observations = np.empty((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.empty((capacity,), dtype=np.float32)
        self.position = 0  # next slot to write
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(
        self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray
    ) -> None:
        """Append a batch of K transitions (arrays with leading dimension K), overwriting the oldest."""
        k = len(rew)
        if k == 0:
            return
        if k > self.capacity:  # only the newest `capacity` survive anyway
            obs, act, rew, next_obs, terminated = (
                x[-self.capacity :] for x in (obs, act, rew, next_obs, terminated)
            )
            k = self.capacity
        idx = (self.position + np.arange(k)) % self.capacity
        self.observations[idx] = obs
        self.actions[idx] = np.asarray(act).reshape(k, self.act_dim)
        self.rewards[idx] = rew
        self.next_observations[idx] = next_obs
        self.terminated[idx] = terminated
        self.position = int((self.position + k) % self.capacity)
        self.size = min(self.size + k, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """A uniform batch (with replacement, indices in one call): obs, act, rew, next_obs, terminated."""
        idx = rng.integers(0, self.size, size=batch_size)
        return tuple(getattr(self, f)[idx] for f in _FIELDS)

    def stored(self, name: str) -> np.ndarray:
        """The filled part of one array ("observations", "actions", ...) in storage order (a view)."""
        return getattr(self, name)[: self.size]

    def chronological(self, name: str) -> np.ndarray:
        """The filled part of one array, oldest transition first."""
        if self.size < self.capacity:  # not wrapped yet: storage order is arrival order
            return self.stored(name)
        return np.roll(self.stored(name), -self.position, axis=0)

    def save(self, path: str | Path) -> None:
        """Write the filled part and the ring position to `path` (.npz) atomically."""
        path = Path(path)
        arrays = {f: self.stored(f) for f in _FIELDS}
        meta = np.array([self.capacity, self.obs_dim, self.act_dim, self.position, self.size], dtype=np.int64)
        with atomic_open(path) as f:
            np.savez(f, meta=meta, **arrays)

    @classmethod
    def load(cls, path: str | Path, capacity: int | None = None) -> ReplayBuffer:
        """Read a buffer written by `save` (no pickle). With another `capacity` the transitions are laid out
        oldest first in the new ring, the newest `capacity` of them if it is smaller, so that the next add
        overwrites the oldest either way."""
        try:
            with np.load(path, allow_pickle=False) as data:
                cap, obs_dim, act_dim, position, size = (int(v) for v in data["meta"])
                saved = cls(cap, obs_dim, act_dim)
                for f in _FIELDS:
                    getattr(saved, f)[:size] = data[f]
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise ConfigError(f"{path}: not a readable replay buffer ({type(e).__name__}: {e})") from None
        saved.size, saved.position = size, position
        if capacity is None or capacity == cap:
            return saved
        buf = cls(capacity, obs_dim, act_dim)
        buf.add(*(saved.chronological(f) for f in _FIELDS))
        return buf
