"""Component columns built straight from numpy as Arrow arrays of the exact types the Rerun SDK builds.

The SDK's `Archetype.columns(...)` validates and converts element by element (100-800 us for one
episode's positions or track); these builders do the same in a few microseconds. `tests/test_recording.py`
checks that every builder gives arrays equal, type included, to the SDK's own conversion.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr

_VEC2_F64 = pa.list_(pa.field("item", pa.float64(), nullable=False), 2)
_VEC2_F32 = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
_STRIP_F64 = pa.list_(pa.field("item", _VEC2_F64, nullable=False))
_STRIP_F32 = pa.list_(pa.field("item", _VEC2_F32, nullable=False))


class _ArrowBatch:
    """The minimal component batch `rr.ComponentColumn` needs: an Arrow array and its descriptor."""

    def __init__(self, array: pa.Array, descriptor: rr.ComponentDescriptor) -> None:
        self._array = array
        self._descriptor = descriptor

    def as_arrow_array(self) -> pa.Array:
        return self._array

    def component_descriptor(self) -> rr.ComponentDescriptor:
        return self._descriptor


def _column(
    descriptor: rr.ComponentDescriptor, array: pa.Array, lengths: np.ndarray | None = None
) -> rr.ComponentColumn:
    return rr.ComponentColumn(descriptor, _ArrowBatch(array, descriptor), lengths=lengths)


def pack_colors(rgba: np.ndarray) -> np.ndarray:
    """(n, 4) uint8 RGBA -> (n,) uint32 0xRRGGBBAA, Rerun's colour encoding."""
    c = np.asarray(rgba, dtype=np.uint32).reshape(-1, 4)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _vec2(values: np.ndarray, kind: pa.DataType, dtype: type) -> pa.Array:
    flat = pa.array(np.ascontiguousarray(values, dtype=dtype).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, type=kind)


def _strips(
    strips: list[np.ndarray], strip_type: pa.DataType, vec_type: pa.DataType, dtype: type
) -> pa.Array:
    lengths = np.array([len(s) for s in strips], dtype=np.int32)
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
    points = _vec2(np.concatenate(strips) if strips else np.zeros((0, 2)), vec_type, dtype)
    return pa.ListArray.from_arrays(offsets, points, type=strip_type)


def geo_points(lat_lon: np.ndarray, colors: np.ndarray) -> list[rr.ComponentColumn]:
    """One point per row: GeoPoints positions (n, 2) and colours (n, 4) uint8."""
    return [
        _column(rr.GeoPoints.descriptor_positions(), _vec2(lat_lon, _VEC2_F64, np.float64)),
        _column(rr.GeoPoints.descriptor_colors(), pa.array(pack_colors(colors))),
    ]


def points2d(positions: np.ndarray, colors: np.ndarray) -> list[rr.ComponentColumn]:
    """One point per row: Points2D positions (n, 2) and colours (n, 4) uint8."""
    return [
        _column(rr.Points2D.descriptor_positions(), _vec2(positions, _VEC2_F32, np.float32)),
        _column(rr.Points2D.descriptor_colors(), pa.array(pack_colors(colors))),
    ]


def segments2d(segments: np.ndarray, colors: np.ndarray) -> list[rr.ComponentColumn]:
    """One two-point strip per row: LineStrips2D strips from (m, 2, 2) segments, colours (m, 4) uint8."""
    segments = np.asarray(segments)
    offsets = pa.array(np.arange(0, 2 * len(segments) + 1, 2, dtype=np.int32))
    points = _vec2(segments.reshape(-1, 2), _VEC2_F32, np.float32)
    strips = pa.ListArray.from_arrays(offsets, points, type=_STRIP_F32)
    return [
        _column(rr.LineStrips2D.descriptor_strips(), strips),
        _column(rr.LineStrips2D.descriptor_colors(), pa.array(pack_colors(colors))),
    ]


def geo_line_strings(
    strips: list[np.ndarray], colors: np.ndarray, radius: float, strips_per_row: list[int]
) -> list[rr.ComponentColumn]:
    """GeoLineStrings rows: `strips_per_row[i]` strips of (k, 2) lat/lon each, one colour per strip."""
    lengths = np.asarray(strips_per_row)
    radii = pa.array(np.full(len(strips), radius, dtype=np.float32))
    return [
        _column(
            rr.GeoLineStrings.descriptor_line_strings(),
            _strips(strips, _STRIP_F64, _VEC2_F64, np.float64),
            lengths,
        ),
        _column(rr.GeoLineStrings.descriptor_radii(), radii, lengths),
        _column(rr.GeoLineStrings.descriptor_colors(), pa.array(pack_colors(colors)), lengths),
    ]


def scalars(values: np.ndarray) -> list[rr.ComponentColumn]:
    """One scalar per row."""
    return [_column(rr.Scalars.descriptor_scalars(), pa.array(np.asarray(values, dtype=np.float64)))]
