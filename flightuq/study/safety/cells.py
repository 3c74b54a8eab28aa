"""One file per (agent, shift, arm): `cells/<agent>/<shift>/<arm>.json` (rows, switching, threshold), and
for the policy alone `<arm>.npz` (every decision's scores). Each is written atomically, the .npz before the
.json, so a .json present means the cell is complete: the study skips it and the report reads it."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write, read_json

CELLS = "cells"
FORMAT = 1


@dataclass
class Cell:
    agent: str
    shift: str
    arm: str
    backend: str
    rows: list[dict[str, Any]]
    threshold: float | None = None
    switching: dict[str, Any] | None = None
    wall_s: float = 0.0
    scores: list[np.ndarray] | None = None  # per episode, (decisions, 2): s_e, s_a

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "agent": self.agent,
            "shift": self.shift,
            "arm": self.arm,
            "backend": self.backend,
            "threshold": self.threshold,
            "switching": self.switching,
            "wall_s": self.wall_s,
            "rows": self.rows,
        }


def safe(name: str) -> str:
    return name.replace("/", "__").replace("=", "-")


def cell_path(folder: Path, agent: str, shift: str, arm: str) -> Path:
    return Path(folder) / CELLS / safe(agent) / shift / f"{arm}.json"


def has_cell(folder: Path, agent: str, shift: str, arm: str) -> bool:
    return cell_path(folder, agent, shift, arm).is_file()


def write_cell(folder: Path, cell: Cell) -> Path:
    path = cell_path(folder, cell.agent, cell.shift, cell.arm)
    path.parent.mkdir(parents=True, exist_ok=True)
    if cell.scores is not None:
        lengths = np.array([len(s) for s in cell.scores], dtype=np.int64)
        flat = np.concatenate(cell.scores) if cell.scores else np.zeros((0, 2))
        buffer = io.BytesIO()
        np.savez(buffer, scores=flat.astype(np.float64), lengths=lengths)
        atomic_write(path.with_suffix(".npz"), buffer.getvalue())
    atomic_write(path, json.dumps(cell.to_dict(), indent=1, default=_plain))
    return path


def read_cell(path: Path) -> Cell:
    data = read_json(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a safety-study cell of format {FORMAT}")
    scores = None
    npz = path.with_suffix(".npz")
    if npz.is_file():
        with np.load(npz, allow_pickle=False) as f:
            flat, lengths = f["scores"], f["lengths"]
        scores = np.split(flat, np.cumsum(lengths)[:-1]) if len(lengths) else []
    return Cell(
        data["agent"],
        data["shift"],
        data["arm"],
        data["backend"],
        data["rows"],
        data.get("threshold"),
        data.get("switching"),
        data.get("wall_s", 0.0),
        scores,
    )


def read_cells(folder: Path) -> list[Cell]:
    """Every complete cell under folder/cells, in a stable order."""
    root = Path(folder) / CELLS
    return [read_cell(p) for p in sorted(root.glob("*/*/*.json"))] if root.is_dir() else []


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")
