"""`ScalarOps` against numpy on arrays, bit for bit: the single env's float path runs numpy's own kernels, so a
float's result must not depend on the length of the array it is in (numpy's SIMD loops finish an array's
tail with the same per-element arithmetic), nor on its stride."""

from __future__ import annotations

import numpy as np
import pytest

from flightuq.numeric import ScalarOps

RNG = np.random.default_rng(0)
N = 4099  # not a multiple of any SIMD width


def _spread(n: int) -> np.ndarray:
    """Arguments of every size the kernels meet: angles in radians, distances in m, and a few edge values."""
    parts = [
        RNG.uniform(-4 * np.pi, 4 * np.pi, n // 2),
        RNG.uniform(-1, 1, n // 4) * 10.0 ** RNG.uniform(-12, 6, n // 4),
    ]
    edges = np.array([0.0, -0.0, 1e-300, np.pi / 2, -np.pi, 709.0, -745.0, 1.5e5])
    x = np.concatenate([*parts, edges])
    return np.concatenate([x, RNG.uniform(-3, 3, n - len(x))])


UNARY = {
    "sin": (np.sin, _spread(N)),
    "cos": (np.cos, _spread(N)),
    "tan": (np.tan, _spread(N)),
    "arctan": (np.arctan, _spread(N)),
    "exp": (np.exp, -np.square(RNG.uniform(-27, 27, N))),  # exp(-h²), as rewards and terminations take it
    "sqrt": (np.sqrt, np.abs(_spread(N))),
    "radians": (np.radians, _spread(N) * 57.0),
    "degrees": (np.degrees, _spread(N)),
    "sinc": (np.sinc, np.concatenate([np.zeros(9), RNG.uniform(-0.2, 0.2, N - 9)])),  # θ = 0 included
}
BINARY = {
    "arctan2": (np.arctan2, _spread(N), _spread(N)),
    "hypot": (np.hypot, _spread(N) * 1e3, _spread(N) * 1e3),
}
# One element, the SIMD widths of float64 (2, 4, 8 lanes, unrolled) and each of them with a tail.
LENGTHS = (1, 2, 3, 4, 5, 7, 8, 9, 15, 16, 17, 31, 32, 33, 63, 64, 65, 1000, N)


def _in_pieces(f, length: int, *args: np.ndarray) -> np.ndarray:
    return np.concatenate([f(*(a[i : i + length] for a in args)) for i in range(0, N, length)])


@pytest.mark.parametrize("name", sorted(UNARY))
def test_each_scalar_function_gives_numpys_bits_whatever_the_array_length(name):
    f, x = UNARY[name]
    scalar = np.array([getattr(ScalarOps, name)(v) for v in x.tolist()])
    for length in LENGTHS:
        np.testing.assert_array_equal(_in_pieces(f, length, x), scalar, err_msg=f"length {length}")
    strided = np.repeat(x, 3)[::3]  # as a column of a wider array: the same values at another stride
    np.testing.assert_array_equal(f(strided), scalar)


@pytest.mark.parametrize("name", sorted(BINARY))
def test_each_binary_scalar_function_gives_numpys_bits_whatever_the_array_length(name):
    f, y, x = BINARY[name]
    scalar = np.array([getattr(ScalarOps, name)(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)])
    for length in LENGTHS:
        np.testing.assert_array_equal(_in_pieces(f, length, y, x), scalar, err_msg=f"length {length}")
    np.testing.assert_array_equal(f(np.repeat(y, 2)[::2], np.repeat(x, 2)[::2]), scalar)
