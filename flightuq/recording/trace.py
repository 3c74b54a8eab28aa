"""What the recorder is given: one episode's per-decision arrays and its controller switch events.

These are plain data, independent of Rerun, so env loops, deployment and tests build them the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# Per-decision arrays every trace has, then the ones only uncertainty-aware runs have.
REQUIRED_SERIES = (
    "step",
    "sim_time_s",
    "lat_deg",
    "lon_deg",
    "heading_deg",
    "altitude_m",
    "airspeed_mps",
    "p_d",
    "reward",
    "mode",
)
OPTIONAL_SERIES = ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold")
ALL_SERIES = (*REQUIRED_SERIES, *OPTIONAL_SERIES)


@dataclass(frozen=True)
class SwitchEvent:
    """The controller changed from `from_mode` to `to_mode` at decision `step`; `values` decided it."""

    step: int
    sim_time_s: float
    from_mode: str
    to_mode: str
    values: dict[str, float] = field(default_factory=dict)

    def describe(self) -> str:
        shown = ", ".join(f"{k}={v:.4g}" for k, v in self.values.items())
        return f"step {self.step}: {self.from_mode} -> {self.to_mode}" + (f" ({shown})" if shown else "")


@dataclass
class EpisodeTrace:
    """One episode, one entry per decision (all arrays of the same length n).

    `mode[i]` is the controller ("policy" | "heuristic") that chose the action at decision i; the
    position at i is where the aircraft was when it decided. Uncertainties are optional: `u_e`, `u_a`
    raw, `u_e_norm`, `u_a_norm` normalised, `threshold` the switching threshold. `switches` lists the
    controller switch events; when None they are derived from changes in `mode`.
    """

    step: np.ndarray
    sim_time_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    heading_deg: np.ndarray
    altitude_m: np.ndarray
    airspeed_mps: np.ndarray
    p_d: np.ndarray
    reward: np.ndarray
    mode: np.ndarray
    u_e: np.ndarray | None = None
    u_a: np.ndarray | None = None
    u_e_norm: np.ndarray | None = None
    u_a_norm: np.ndarray | None = None
    threshold: np.ndarray | None = None
    outcome: str | None = None
    switches: list[SwitchEvent] | None = None

    def __post_init__(self) -> None:
        for name in ALL_SERIES:
            value = getattr(self, name)
            if value is None:
                continue
            if name == "mode":
                arr = np.asarray(value, dtype=object).astype(str)
            elif name == "step":
                arr = np.asarray(value, dtype=np.int64)
            else:
                arr = np.asarray(value, dtype=np.float64)
            if arr.ndim != 1:
                raise ValueError(f"EpisodeTrace.{name}: expected a 1-D array, got shape {arr.shape}")
            object.__setattr__(self, name, arr)
        n = len(self.step)
        for name in ALL_SERIES:
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ValueError(f"EpisodeTrace.{name}: length {len(value)}, expected {n} (len(step))")

    def __len__(self) -> int:
        return len(self.step)

    def switch_events(self) -> list[SwitchEvent]:
        """The explicit `switches`, or one event per change of `mode` with the uncertainties at that step."""
        if self.switches is not None:
            return list(self.switches)
        changed = np.flatnonzero(self.mode[1:] != self.mode[:-1]) + 1
        events = []
        for i in changed:
            values = {
                name: float(getattr(self, name)[i])
                for name in OPTIONAL_SERIES
                if getattr(self, name) is not None
            }
            events.append(
                SwitchEvent(
                    int(self.step[i]),
                    float(self.sim_time_s[i]),
                    str(self.mode[i - 1]),
                    str(self.mode[i]),
                    values,
                )
            )
        return events

    @classmethod
    def from_rows(
        cls,
        rows: list[dict[str, Any]],
        *,
        outcome: str | None = None,
        switches: list[SwitchEvent] | None = None,
    ) -> EpisodeTrace:
        """Build a trace from per-step dicts (the keys of `REQUIRED_SERIES`, optional ones where present)."""
        if not rows:
            raise ValueError("EpisodeTrace.from_rows: no rows")
        columns: dict[str, Any] = {}
        for name in REQUIRED_SERIES:
            missing = [i for i, r in enumerate(rows) if name not in r]
            if missing:
                raise ValueError(f"EpisodeTrace.from_rows: row {missing[0]} has no '{name}'")
            columns[name] = [r[name] for r in rows]
        for name in OPTIONAL_SERIES:
            present = [name in r and r[name] is not None for r in rows]
            if all(present):
                columns[name] = [r[name] for r in rows]
            elif any(present):
                raise ValueError(f"EpisodeTrace.from_rows: '{name}' is given on some rows only")
        return cls(**columns, outcome=outcome, switches=switches)
