"""One implementation of the task's formulas for numpy arrays and for plain floats.

The vector env steps thousands of aircraft through numpy; the single env steps one, where numpy's per-call
overhead on 1-element arrays would cost ~10x the arithmetic. The kernels are written once against a small
"array namespace" `xp`: `numpy` itself, or `ScalarOps` below, which provides the same functions for Python
floats (numpy's own kernels one float at a time, and its formulas, e.g. `sinc`, so both paths give the same
numbers).
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

_EPS = float(np.finfo(np.float64).eps)


class ScalarOps:
    """The subset of numpy the kernels use, for Python floats.

    Every function that is not correctly rounded (sin, cos, exp, tan, arctan, arctan2, hypot) is numpy's own
    ufunc on the float, so both paths run the same kernel: numpy's SIMD loops compute each element alike
    whatever the array's length (tests/test_numeric.py checks, tails included), while libm's `math.sin` and
    numpy's SIMD sin differ in the last bit on some CPUs. `math` only where IEEE 754 fixes the result (sqrt,
    floor, one multiplication in radians/degrees). So a single env and a vector env produce bit-identical
    trajectories on any machine (tests/test_kinematic_env.py checks).
    """

    pi = math.pi
    sqrt = staticmethod(math.sqrt)
    floor = staticmethod(math.floor)

    @staticmethod
    def sin(x: float) -> float:
        return float(np.sin(x))

    @staticmethod
    def cos(x: float) -> float:
        return float(np.cos(x))

    @staticmethod
    def exp(x: float) -> float:
        return float(np.exp(x))

    @staticmethod
    def tan(x: float) -> float:
        return float(np.tan(x))

    @staticmethod
    def arctan(x: float) -> float:
        return float(np.arctan(x))

    @staticmethod
    def arctan2(y: float, x: float) -> float:
        return float(np.arctan2(y, x))

    @staticmethod
    def hypot(x: float, y: float) -> float:
        return float(np.hypot(x, y))

    radians = staticmethod(math.radians)
    degrees = staticmethod(math.degrees)
    abs = staticmethod(abs)
    minimum = staticmethod(min)
    maximum = staticmethod(max)

    @staticmethod
    def logical_and(a: bool, b: bool) -> bool:
        return bool(a and b)

    @staticmethod
    def logical_or(a: bool, b: bool) -> bool:
        return bool(a or b)

    @staticmethod
    def logical_not(a: bool) -> bool:
        return not a

    @staticmethod
    def sign(x: float) -> float:
        return (x > 0.0) - (x < 0.0)

    @staticmethod
    def where(cond: bool, a: Any, b: Any) -> Any:
        return a if cond else b

    @staticmethod
    def sinc(x: float) -> float:
        y = math.pi * x  # numpy.sinc's own formula, eps included
        y = y if y else _EPS
        return float(np.sin(y)) / y


def namespace(x: Any) -> ModuleType | type[ScalarOps]:
    """`numpy` for arrays, `ScalarOps` for Python floats."""
    return np if isinstance(x, np.ndarray) else ScalarOps
