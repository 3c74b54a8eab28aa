"""Read flightuq recordings back in tests: `Recording(path)` over `rerun.chunk.RrdReader`, and
`same_content` (`rerun rrd compare`).

Works on complete files and on the `.partial.rrd` a killed run leaves (which has no footer).
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import Chunk, RrdReader

from flightuq.recording.transport.files import rerun_cli_run

_NUMPY_CHANNEL_TYPES = {
    6: np.uint8,
    7: np.int8,
    8: np.uint16,
    9: np.int16,
    10: np.uint32,
    11: np.int32,
    12: np.uint64,
    13: np.int64,
    33: np.float16,
    34: np.float32,
    35: np.float64,
}
_CONTROL = "rerun.controls.RowId"


@dataclass(frozen=True)
class ViewInfo:
    kind: str  # Rerun's view class: "Map", "2D", "TimeSeries", "StateTimeline", "TextLog", ...
    origin: str
    name: str | None


class Recording:
    """All chunks of the first recording in an .rrd, indexed by entity path."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*no footer.*")
            self._reader = RrdReader(self.path)
        self._chunks = self._reader.stream().to_chunks()
        self._by_entity: dict[str, list[Chunk]] = defaultdict(list)
        for chunk in self._chunks:
            self._by_entity[chunk.entity_path].append(chunk)

    @property
    def recording_id(self) -> str:
        return self._reader.recordings()[0].recording_id

    @property
    def application_id(self) -> str:
        return self._reader.recordings()[0].application_id

    def entities(self, prefix: str = "/") -> list[str]:
        return sorted(e for e in self._by_entity if e.startswith(prefix))

    def components(self, entity: str) -> set[str]:
        return {name for c in self._by_entity.get(entity, []) for name in c.to_record_batch().schema.names}

    def rows(
        self, entity: str, component: str, *, timeline: str | None = "step"
    ) -> tuple[np.ndarray | None, list[Any]]:
        """(times, values) of one component, one entry per logged row, sorted by `timeline`.

        `timeline=None` reads the static rows instead (times is None). Times of duration timelines are
        in seconds. Each value is that row's list of instances.
        """
        times: list[Any] = []
        values: list[Any] = []
        for chunk in self._by_entity.get(entity, []):
            if (timeline is None) != chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            if component not in batch.schema.names:
                continue
            if timeline is not None:
                if timeline not in batch.schema.names:
                    continue
                times.append(_time_values(batch.column(timeline)))
            values.extend(batch.column(component).to_pylist())
        if timeline is None:
            return None, values
        if not times:
            return np.array([]), []
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        return t[order], [values[i] for i in order]

    def scalars(self, entity: str, *, timeline: str = "step") -> tuple[np.ndarray, np.ndarray]:
        t, rows = self.rows(entity, "Scalars:scalars", timeline=timeline)
        return t, np.array([r[0] for r in rows], dtype=np.float64)

    def points(
        self, entity: str, component: str = "GeoPoints:positions", *, timeline: str | None = "step"
    ) -> tuple[np.ndarray | None, list[np.ndarray]]:
        """Per row, an (k, 2) array of positions (lat/lon for GeoPoints, metres for Points2D)."""
        t, rows = self.rows(entity, component, timeline=timeline)
        return t, [np.array(r, dtype=np.float64).reshape(-1, 2) for r in rows]

    def strips(
        self, entity: str, component: str = "GeoLineStrings:line_strings", *, timeline: str | None = "step"
    ) -> tuple[np.ndarray | None, list[list[np.ndarray]]]:
        """Per row, the list of (k, 2) line strips."""
        t, rows = self.rows(entity, component, timeline=timeline)
        return t, [[np.array(s, dtype=np.float64).reshape(-1, 2) for s in r] for r in rows]

    def text_logs(self, entity: str, *, timeline: str = "step") -> list[dict[str, Any]]:
        """TextLog rows with their time, text, level and any extra (AnyValues) components."""
        out: list[dict[str, Any]] = []
        for chunk in self._by_entity.get(entity, []):
            batch = chunk.to_record_batch()
            if "TextLog:text" not in batch.schema.names:
                continue
            columns = {n: batch.column(n) for n in batch.schema.names if n != _CONTROL}
            times = _time_values(columns.pop(timeline)) if timeline in columns else [None] * batch.num_rows
            for name in list(columns):
                if _is_index(batch.schema.field(name)):
                    columns.pop(name)
            plain = {n: c.to_pylist() for n, c in columns.items()}
            for i in range(batch.num_rows):
                row: dict[str, Any] = {timeline: times[i]}
                for name, vals in plain.items():
                    v = vals[i]
                    key = {"TextLog:text": "text", "TextLog:level": "level"}.get(name, name)
                    row[key] = v[0] if isinstance(v, list) and len(v) == 1 else v
                out.append(row)
        return sorted(out, key=lambda r: (r[timeline] is None, r[timeline] or 0))

    def images(
        self, entity: str, *, timeline: str | None = "step", archetype: str = "DepthImage"
    ) -> tuple[np.ndarray | None, list[np.ndarray]]:
        """Decoded single-channel images (rows top to bottom as drawn); `timeline=None`: static ones."""
        t, buffers = self.rows(entity, f"{archetype}:buffer", timeline=timeline)
        _, formats = self.rows(entity, f"{archetype}:format", timeline=timeline)
        images = []
        for buf, fmt in zip(buffers, formats, strict=True):
            f = fmt[0]
            dtype = _NUMPY_CHANNEL_TYPES[f["channel_datatype"]]
            images.append(np.frombuffer(bytes(buf[0]), dtype=dtype).reshape(f["height"], f["width"]))
        return t, images

    def views(self) -> list[ViewInfo]:
        """The views of the stored default blueprint."""
        blueprints = self._reader.blueprints()
        if not blueprints:
            return []
        out = []
        for chunk in self._reader.stream(store=blueprints[0]).to_chunks():
            batch = chunk.to_record_batch()
            if "ViewBlueprint:class_identifier" not in batch.schema.names:
                continue
            names = batch.schema.names
            col = {n: batch.column(n).to_pylist() for n in names if n.startswith("ViewBlueprint:")}
            for i in range(batch.num_rows):
                name = col.get("ViewBlueprint:display_name", [None] * batch.num_rows)[i]
                out.append(
                    ViewInfo(
                        col["ViewBlueprint:class_identifier"][i][0],
                        col["ViewBlueprint:space_origin"][i][0],
                        name[0] if name else None,
                    )
                )
        return out

    def properties(self) -> dict[str, Any]:
        """Recording properties as {"<property>:<component>": value}."""
        out = {}
        for entity, chunks in self._by_entity.items():
            if not entity.startswith("/__properties"):
                continue
            for chunk in chunks:
                batch = chunk.to_record_batch()
                for name in batch.schema.names:
                    if name == _CONTROL:
                        continue
                    v = batch.column(name).to_pylist()[-1]
                    prefix = entity.removeprefix("/__properties").strip("/")
                    key = f"{prefix}:{name}" if prefix else name
                    out[key] = v[0] if isinstance(v, list) and len(v) == 1 else v
        return out


def _is_index(field: pa.Field) -> bool:
    return (field.metadata or {}).get(b"rerun:kind") == b"index"


def _time_values(column: pa.Array) -> np.ndarray:
    if pa.types.is_duration(column.type):
        return column.cast(pa.int64()).to_numpy(zero_copy_only=False) / 1e9
    if pa.types.is_timestamp(column.type):
        return column.cast(pa.int64()).to_numpy(zero_copy_only=False)
    return column.to_numpy(zero_copy_only=False)


def same_content(a: str | Path, b: str | Path) -> tuple[bool, str]:
    """`rerun rrd compare --unordered A B`: whether two recordings hold the same data (row ids and times of
    logging aside), and its output.

    Unordered, as Rerun advises for a semantic comparison: its pipelines are asynchronous, so the same
    content can reach a file in another order.
    """
    result = rerun_cli_run("rrd", "compare", "--unordered", str(a), str(b))
    return result.returncode == 0, (result.stdout + result.stderr).strip()
