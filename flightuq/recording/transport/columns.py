"""Component columns built straight from numpy as Arrow arrays of the exact types the Rerun SDK builds,
and record batches that carry many entities' columns to Rerun in one call.

The SDK's `Archetype.columns(...)` validates and converts element by element (100-800 us for one
episode's positions or track); these builders do the same in a few microseconds (`tests/test_recording.py`
checks that each gives arrays equal, type included, to the SDK's own conversion). Each `send_columns`
call also pays ~30 us of SDK Python, and an episode block touches ~12-20 entities, so a `RowBatch` holds
the columns of every entity that shares one index (the block's decisions) in one Arrow record batch whose
fields name their entity and component in Rerun's metadata; Rust splits it into one chunk per entity, and
`send` hands all of a block's batches over in one call. Every row of a batch holds a value for each of
its columns: Rerun keeps a null cell as a row, so entities logged on fewer rows get a batch of their own.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk

_VEC2_F64 = pa.list_(pa.field("item", pa.float64(), nullable=False), 2)
_VEC2_F32 = pa.list_(pa.field("item", pa.float32(), nullable=False), 2)
_STRIP_F64 = pa.list_(pa.field("item", _VEC2_F64, nullable=False))
_STRIP_F32 = pa.list_(pa.field("item", _VEC2_F32, nullable=False))
_DURATION_NS = pa.duration("ns")


@dataclass(frozen=True, slots=True)
class Column:
    """One component over a run of rows: `values` holds every row's instances back to back, row i has
    `lengths[i]` of them (None: one per row)."""

    descriptor: rr.ComponentDescriptor
    values: pa.Array
    lengths: np.ndarray | None = None

    def component_column(self) -> rr.ComponentColumn:
        """The same column for `send_columns`."""
        return rr.ComponentColumn(
            self.descriptor, _ArrowBatch(self.values, self.descriptor), lengths=self.lengths
        )


class _ArrowBatch:
    """The minimal component batch `rr.ComponentColumn` needs: an Arrow array and its descriptor."""

    def __init__(self, array: pa.Array, descriptor: rr.ComponentDescriptor) -> None:
        self._array = array
        self._descriptor = descriptor

    def as_arrow_array(self) -> pa.Array:
        return self._array

    def component_descriptor(self) -> rr.ComponentDescriptor:
        return self._descriptor


def component_columns(columns: Iterable[Column]) -> list[rr.ComponentColumn]:
    return [c.component_column() for c in columns]


def owned(values: np.ndarray, kind: pa.DataType | None = None) -> pa.Array:
    """A numeric Arrow array holding a copy of `values` in Arrow's own memory.

    `pa.array(ndarray)` wraps numpy's memory instead, and freeing such a buffer takes the GIL: Rerun frees
    sent chunks on its own threads, which would then keep taking the GIL from the episode loop. Buffers
    from Arrow's pool are freed without it (tests/test_recording.py checks the copy).
    """
    a = np.ascontiguousarray(values).reshape(-1)
    buffer = pa.allocate_buffer(a.nbytes)
    np.frombuffer(buffer, dtype=a.dtype)[:] = a
    return pa.Array.from_buffers(kind or pa.from_numpy_dtype(a.dtype), len(a), [None, buffer])


def pack_colors(rgba: np.ndarray) -> np.ndarray:
    """(n, 4) uint8 RGBA -> (n,) uint32 0xRRGGBBAA, Rerun's colour encoding."""
    c = np.asarray(rgba, dtype=np.uint32).reshape(-1, 4)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | c[:, 3]


def _vec2(values: np.ndarray, kind: pa.DataType, dtype: type) -> pa.Array:
    flat = owned(np.asarray(values, dtype=dtype))
    return pa.FixedSizeListArray.from_arrays(flat, type=kind)


def _offsets(lengths: np.ndarray) -> pa.Array:
    out = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, out=out[1:])
    return owned(out)


@functools.lru_cache(maxsize=64)
def _one_per_row(n: int) -> pa.Array:
    return owned(np.arange(n + 1, dtype=np.int32))


def geo_points(lat_lon: np.ndarray, colors: np.ndarray) -> list[Column]:
    """One point per row: GeoPoints positions (n, 2) and colours (n, 4) uint8."""
    return [
        Column(rr.GeoPoints.descriptor_positions(), _vec2(lat_lon, _VEC2_F64, np.float64)),
        Column(rr.GeoPoints.descriptor_colors(), owned(pack_colors(colors))),
    ]


def points2d(positions: np.ndarray, colors: np.ndarray) -> list[Column]:
    """One point per row: Points2D positions (n, 2) and colours (n, 4) uint8."""
    return [
        Column(rr.Points2D.descriptor_positions(), _vec2(positions, _VEC2_F32, np.float32)),
        Column(rr.Points2D.descriptor_colors(), owned(pack_colors(colors))),
    ]


def segments2d(segments: np.ndarray, colors: np.ndarray) -> list[Column]:
    """One two-point strip per row: LineStrips2D strips from (m, 2, 2) segments, colours (m, 4) uint8."""
    segments = np.asarray(segments)
    points = _vec2(segments.reshape(-1, 2), _VEC2_F32, np.float32)
    strips = pa.ListArray.from_arrays(
        owned(np.arange(0, 2 * len(segments) + 1, 2, dtype=np.int32)), points, type=_STRIP_F32
    )
    return [
        Column(rr.LineStrips2D.descriptor_strips(), strips),
        Column(rr.LineStrips2D.descriptor_colors(), owned(pack_colors(colors))),
    ]


def geo_line_strings_flat(
    points: np.ndarray,
    strip_lengths: np.ndarray,
    colors: np.ndarray,
    radius: float,
    strips_per_row: Sequence[int] | np.ndarray,
) -> list[Column]:
    """GeoLineStrings rows from flat data: strip k is the next `strip_lengths[k]` rows of `points` (lat, lon),
    with colour `colors[k]`; row i holds the next `strips_per_row[i]` strips."""
    lengths = np.asarray(strips_per_row, dtype=np.int64)
    strips = pa.ListArray.from_arrays(
        _offsets(np.asarray(strip_lengths)), _vec2(points, _VEC2_F64, np.float64), type=_STRIP_F64
    )
    radii = owned(np.full(len(strip_lengths), radius, dtype=np.float32))
    return [
        Column(rr.GeoLineStrings.descriptor_line_strings(), strips, lengths),
        Column(rr.GeoLineStrings.descriptor_radii(), radii, lengths),
        Column(rr.GeoLineStrings.descriptor_colors(), owned(pack_colors(colors)), lengths),
    ]


def geo_line_strings(
    strips: list[np.ndarray], colors: np.ndarray, radius: float, strips_per_row: list[int]
) -> list[Column]:
    """GeoLineStrings rows: `strips_per_row[i]` strips of (k, 2) lat/lon each, one colour per strip."""
    points = np.concatenate(strips) if strips else np.zeros((0, 2))
    return geo_line_strings_flat(points, np.array([len(s) for s in strips]), colors, radius, strips_per_row)


def scalars(values: np.ndarray) -> list[Column]:
    """One scalar per row."""
    return [Column(rr.Scalars.descriptor_scalars(), owned(np.asarray(values, dtype=np.float64)))]


def as_row(components: Any) -> list[Column]:
    """Any archetype (or `rr.AnyValues`) as one row, converted by the SDK as `rr.log` would convert it.

    For content built once and cached (the scene, per-quantity series styles): the SDK's conversion is slow
    but exact, and its arrays can be sent again by later recorders at no cost.
    """
    out = []
    for batch in components.as_component_batches():
        array = batch.as_arrow_array()
        out.append(Column(batch.component_descriptor(), array, np.array([len(array)])))
    return out


@functools.cache
def any_value_descriptor(name: str) -> rr.ComponentDescriptor:
    """The descriptor `rr.AnyValues(name=...)` gives its component (constructing one costs ~100 us)."""
    return rr.ComponentDescriptor(name)


_PLAIN_TYPES = {str: pa.string(), float: pa.float64(), bool: pa.bool_(), int: pa.int64()}


def any_values(values: Sequence[Any]) -> pa.Array:
    """One value per row, typed as `rr.AnyValues` types them (`pa.array`'s inference); plain types are
    named here, since inferring costs ~35 us a call (pyarrow looks for pandas each time)."""
    kinds = {type(v) for v in values}
    if len(kinds) == 1 and (kind := _PLAIN_TYPES.get(kinds.pop())) is not None:
        return pa.array(values, kind)
    return pa.array(values)


def sequence_index(values: np.ndarray | Sequence[int]) -> pa.Array:
    """A sequence timeline's values (int64), as `rr.TimeColumn(sequence=...)` and `set_time` give them."""
    return owned(np.asarray(values, dtype=np.int64))


def duration_index(seconds: np.ndarray | Sequence[float], *, rounded: bool = False) -> pa.Array:
    """A duration timeline in ns from seconds: truncated as `rr.TimeColumn(duration=...)` does, or
    `rounded` as `set_time(duration=...)` does (rows that used to be logged with `rr.log`)."""
    ns = np.asarray(seconds, dtype=np.float64) * 1e9
    return owned((np.round(ns) if rounded else ns).astype(np.int64), _DURATION_NS)


@functools.lru_cache(maxsize=256)
def _descriptor_metadata(archetype: str | None, component: str, component_type: str | None) -> dict:
    md = {b"rerun:kind": b"data", b"rerun:component": component.encode()}
    if archetype:
        md[b"rerun:archetype"] = archetype.encode()
    if component_type:
        md[b"rerun:component_type"] = component_type.encode()
    return md


class RowBatch:
    """Columns of any number of entities on one shared index (`index`: timeline name -> values, all of
    one length), or static ones (`index=None`, one row each), sent together by `send`."""

    def __init__(self, index: dict[str, pa.Array] | None) -> None:
        self.static = index is None
        self.num_rows: int | None = 1 if index is None else None
        self._fields: list[pa.Field] = []
        self._arrays: list[pa.Array] = []
        self._components = 0
        for name, values in (index or {}).items():
            self._check_rows(len(values), name)
            self._fields.append(
                pa.field(
                    name,
                    values.type,
                    nullable=False,
                    metadata={b"rerun:kind": b"index", b"rerun:index_name": name.encode()},
                )
            )
            self._arrays.append(values)

    def _check_rows(self, n: int, what: str) -> None:
        if self.num_rows is None:
            self.num_rows = n
        elif n != self.num_rows:
            raise ValueError(f"RowBatch: {what} has {n} rows, the batch {self.num_rows}")

    def add(self, entity: str, columns: Iterable[Column]) -> RowBatch:
        """Add `entity`'s columns; each must have a value on every row of the batch."""
        entity_md = entity.encode()
        for column in columns:
            if column.lengths is None:
                n = len(column.values)
                offsets = _one_per_row(n)
            else:
                n = len(column.lengths)
                offsets = _offsets(column.lengths)
            d = column.descriptor
            self._check_rows(n, f"{entity}:{d.component}")
            array = pa.ListArray.from_arrays(offsets, column.values)
            metadata = {
                **_descriptor_metadata(d.archetype, d.component, d.component_type),
                b"rerun:entity_path": entity_md,
            }
            self._fields.append(pa.field(f"{entity}:{d.component}", array.type, metadata=metadata))
            self._arrays.append(array)
            self._components += 1
        return self

    def __bool__(self) -> bool:
        return self._components > 0

    def record_batch(self) -> pa.RecordBatch:
        return pa.RecordBatch.from_arrays(self._arrays, schema=pa.schema(self._fields))

    def chunks(self) -> list[Chunk]:
        """One chunk per entity (none for an empty batch)."""
        if not self:
            return []
        return Chunk.from_record_batch(self.record_batch(), **({"index": None} if self.static else {}))


def send(stream: rr.RecordingStream, *batches: RowBatch | None) -> None:
    """Send the non-empty batches' chunks to `stream` in one call, in order."""
    chunks = [chunk for batch in batches if batch for chunk in batch.chunks()]
    if chunks:
        stream.send_chunks(chunks)


def text(descriptor: rr.ComponentDescriptor, values: np.ndarray | Sequence[str]) -> list[Column]:
    """One string per row."""
    return [Column(descriptor, pa.array(np.asarray(values, dtype=object).tolist(), pa.string()))]
