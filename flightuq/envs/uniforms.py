"""Per-aircraft streams of U[0, 1) draws, pulled from each env's own generator in blocks.

Every random number an env uses (start position and heading, detection) comes from its stream, so n single envs
and one vector env of n aircraft with the same seeds consume identical sequences — while the vector env draws
for all its aircraft with one array lookup instead of n generator calls per decision.
"""

from __future__ import annotations

import numpy as np

BLOCK = 256


class UniformStreams:
    def __init__(self, generators: list[np.random.Generator], block: int = BLOCK) -> None:
        self.generators = generators
        self.block = block
        self._buf = np.empty((len(generators), block))
        self._pos = np.full(len(generators), block)  # empty: refilled on first use

    def get_state(self) -> tuple[dict[str, np.ndarray], list[dict]]:
        """(buffered draws and positions, the generators' states): what `from_state` rebuilds exactly."""
        return {"uniforms": self._buf.copy(), "uniform_pos": self._pos.copy()}, [
            g.bit_generator.state for g in self.generators
        ]

    @classmethod
    def from_state(cls, arrays: dict[str, np.ndarray], generator_states: list[dict]) -> UniformStreams:
        generators = []
        for state in generator_states:
            g = np.random.Generator(getattr(np.random, state["bit_generator"])())
            g.bit_generator.state = state
            generators.append(g)
        streams = cls(generators, block=arrays["uniforms"].shape[1])
        streams._buf[:] = arrays["uniforms"]
        streams._pos[:] = arrays["uniform_pos"]
        return streams

    def take(self, idx: np.ndarray, count: int = 1) -> np.ndarray:
        """`count` draws for each stream in `idx`: shape (len(idx), count)."""
        short = idx[self._pos[idx] + count > self.block]
        for i in short:  # a block runs out every `block` draws: rare, so a loop is fine
            self._buf[i] = self.generators[i].random(self.block)
            self._pos[i] = 0
        # Positions in the flattened buffer: one flat gather costs half of a (row, column) one.
        flat = (idx * self.block + self._pos[idx])[:, None] + np.arange(count)
        self._pos[idx] += count
        return np.take(self._buf, flat)


class UniformStream:
    """The single env's stream: same blocks and refill rule as one row of `UniformStreams`, as Python floats."""

    def __init__(self, generator: np.random.Generator, block: int = BLOCK) -> None:
        self.generator = generator
        self.block = block
        self._buf: list[float] = []
        self._pos = block

    def take(self, count: int = 1) -> list[float]:
        if self._pos + count > self.block:
            self._buf = self.generator.random(self.block).tolist()
            self._pos = 0
        self._pos += count
        return self._buf[self._pos - count : self._pos]
