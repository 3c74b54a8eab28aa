"""One flown episode as plain per-decision arrays: what tables, JSON reports, comparisons and recordings read.

Every single-env and batched loop, the deployment monitor and the tests build the same `Episode`, so a
new consumer reads one shape. It is independent of Rerun and of torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightuq.envs.info_keys import WEATHER_INFO_KEYS

# Per-state arrays every episode has, then the ones only some have (a backend's extra state, a controller's
# uncertainty, the deployment monitor's normalised scores and threshold).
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
    "controller",
)
OPTIONAL_SERIES = (
    "action",
    "bank_deg",
    "nearest_detector_m",
    "u_e",
    "u_a",
    "u_e_norm",
    "u_a_norm",
    "threshold",
)
FLIGHT_SERIES = (*REQUIRED_SERIES, *OPTIONAL_SERIES)  # every per-state array but the weather's
# Then the weather the aircraft flew (`WEATHER_INFO_KEYS`, from `info`; the loops fill still air where an env
# reports none). The steady wind is the same at every state, kept per state so blocks and slices of an
# episode carry it, and randomised winds differ per episode.
EPISODE_SERIES = (*FLIGHT_SERIES, *WEATHER_INFO_KEYS)  # every per-state array an `Episode` can hold


@dataclass(frozen=True)
class SwitchEvent:
    """Control passed from `from_controller` to `to_controller` at decision `step`; `values` decided it
    (e.g. the raw and normalised uncertainty and the threshold). Position where known (NaN otherwise)."""

    step: int
    sim_time_s: float
    from_controller: str
    to_controller: str
    values: dict[str, float] = field(default_factory=dict)
    lat_deg: float = float("nan")
    lon_deg: float = float("nan")
    reason: str = ""
    channel: str = ""  # the uncertainty channel that decided, for a monitor's switch

    def describe(self) -> str:
        shown = ", ".join(f"{k}={v:.4g}" for k, v in self.values.items())
        where = "" if np.isnan(self.lat_deg) else f" at {self.lat_deg:.3f}°, {self.lon_deg:.3f}°"
        why = f" — {self.reason}" if self.reason else ""
        channel = f" [{self.channel}]" if self.channel else ""
        return (
            f"decision {self.step}{where}: {self.from_controller} -> {self.to_controller}{channel}"
            + (f" ({shown})" if shown else "")
            + why
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "sim_time_s": self.sim_time_s,
            "from": self.from_controller,
            "to": self.to_controller,
            "values": dict(self.values),
            "lat_deg": None if np.isnan(self.lat_deg) else self.lat_deg,
            "lon_deg": None if np.isnan(self.lon_deg) else self.lon_deg,
            "reason": self.reason,
            "channel": self.channel,
        }


@dataclass
class Episode:
    """One episode, one entry per state: the state at each decision, then the final state (n + 1 entries
    for n decisions; all arrays the same length).

    Entry i is where the aircraft was when it took decision i: `controller[i]` names who chose
    `action[i]` (the final state repeats the last controller; its action is NaN), and `reward[i]` is the
    reward received on arriving at state i (0 at the start). `reward_terms` splits `reward` per term (they
    sum to it). The weather series (`WEATHER_INFO_KEYS`) are what was flown through (None: not recorded,
    read as still air). `events` lists the controller switches; when None they are derived from changes of
    `controller`. `index`, `seed`, `outcome`, `failure` and `wall_s` describe the episode as a whole.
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
    controller: np.ndarray
    action: np.ndarray | None = None
    bank_deg: np.ndarray | None = None
    nearest_detector_m: np.ndarray | None = None
    u_e: np.ndarray | None = None
    u_a: np.ndarray | None = None
    u_e_norm: np.ndarray | None = None
    u_a_norm: np.ndarray | None = None
    threshold: np.ndarray | None = None
    track_deg: np.ndarray | None = None
    drift_deg: np.ndarray | None = None
    turbulence_level: np.ndarray | None = None
    wind_north_mps: np.ndarray | None = None
    wind_east_mps: np.ndarray | None = None
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)
    outcome: str | None = None
    events: list[SwitchEvent] | None = None
    index: int = 0
    seed: int | None = None
    failure: str | None = None
    wall_s: float = 0.0

    def __post_init__(self) -> None:
        for name in EPISODE_SERIES:
            value = getattr(self, name)
            if value is None:
                continue
            if name == "controller":
                arr = np.asarray(value, dtype=object).astype(str)
            elif name in ("step", "turbulence_level"):
                arr = np.asarray(value, dtype=np.int64)
            else:
                arr = np.asarray(value, dtype=np.float64)
            if arr.ndim != 1:
                raise ValueError(f"Episode.{name}: expected a 1-D array, got shape {arr.shape}")
            setattr(self, name, arr)
        n = len(self.step)
        for name in EPISODE_SERIES:
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ValueError(f"Episode.{name}: length {len(value)}, expected {n} (len(step))")
        self.reward_terms = {k: np.asarray(v, dtype=np.float64) for k, v in self.reward_terms.items()}
        for name, values in self.reward_terms.items():
            if values.shape != (n,):
                raise ValueError(f"Episode.reward_terms[{name!r}]: shape {values.shape}, expected ({n},)")

    def __len__(self) -> int:
        return len(self.step)

    @property
    def decisions(self) -> int:
        """Decisions taken: one fewer than the states when the final state is included."""
        return max(len(self) - 1, 0)

    @property
    def actions(self) -> np.ndarray:
        """The actions taken, one per decision (for an open-loop replay)."""
        if self.action is None:
            raise ValueError("Episode.actions: this episode has no action series")
        return self.action[: self.decisions].astype(np.float32)

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.reward))

    @property
    def closest_approach_m(self) -> float:
        """The smallest distance to any detector over the episode (inf without detectors or the series)."""
        if self.nearest_detector_m is None or not len(self):
            return float("inf")
        return float(np.min(self.nearest_detector_m))

    @property
    def start_heading_deg(self) -> float:
        return float(self.heading_deg[0])

    @property
    def wind_mps(self) -> tuple[float, float]:
        """The episode's steady wind (north, east), m/s, as the vector it blows towards; (0, 0) without
        the series (still air)."""
        if self.wind_north_mps is None or self.wind_east_mps is None or not len(self):
            return 0.0, 0.0
        return float(self.wind_north_mps[0]), float(self.wind_east_mps[0])

    def decisions_by_controller(self) -> dict[str, int]:
        """How many decisions each controller took."""
        names, counts = np.unique(self.controller[: self.decisions], return_counts=True)
        return {str(k): int(c) for k, c in zip(names, counts, strict=True)}

    def switch_events(self) -> list[SwitchEvent]:
        """The explicit `events`, or one event per change of `controller` with the uncertainties there."""
        if self.events is not None:
            return list(self.events)
        changed = np.flatnonzero(self.controller[1:] != self.controller[:-1]) + 1
        values_from = [
            n for n in ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold") if getattr(self, n) is not None
        ]
        return [
            SwitchEvent(
                int(self.step[i]),
                float(self.sim_time_s[i]),
                str(self.controller[i - 1]),
                str(self.controller[i]),
                {name: float(getattr(self, name)[i]) for name in values_from},
                float(self.lat_deg[i]),
                float(self.lon_deg[i]),
            )
            for i in changed
        ]

    def summary(self) -> dict[str, Any]:
        """The episode's one-line facts, for tables and JSON reports."""
        closest = self.closest_approach_m
        return {
            "episode": self.index,
            "seed": self.seed,
            "start_heading_deg": self.start_heading_deg,
            "outcome": self.outcome,
            "decisions": self.decisions,
            "return": self.episode_return,
            "closest_approach_m": closest if np.isfinite(closest) else None,
            "decisions_by_controller": self.decisions_by_controller(),
            "switches": [e.to_dict() for e in self.switch_events()],
            "wall_s": self.wall_s,
            "failure": self.failure,
        }

    @classmethod
    def from_rows(
        cls,
        rows: list[dict[str, Any]],
        *,
        outcome: str | None = None,
        events: list[SwitchEvent] | None = None,
        **whole: Any,
    ) -> Episode:
        """An episode from per-state dicts (the `REQUIRED_SERIES` keys, optional ones where every row has
        them); `whole` sets the per-episode fields (index, seed, failure, wall_s)."""
        if not rows:
            raise ValueError("Episode.from_rows: no rows")
        columns: dict[str, Any] = {}
        for name in REQUIRED_SERIES:
            missing = [i for i, r in enumerate(rows) if name not in r]
            if missing:
                raise ValueError(f"Episode.from_rows: row {missing[0]} has no '{name}'")
            columns[name] = [r[name] for r in rows]
        for name in (*OPTIONAL_SERIES, *WEATHER_INFO_KEYS):
            present = [name in r and r[name] is not None for r in rows]
            if all(present):
                columns[name] = [r[name] for r in rows]
            elif any(present):
                raise ValueError(f"Episode.from_rows: '{name}' is given on some rows only")
        return cls(**columns, outcome=outcome, events=events, **whole)
