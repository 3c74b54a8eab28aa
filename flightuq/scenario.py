"""Scenario files: one TOML file holds everything a user may change about a task.

The schema below is the single source of truth: loading, validation, `flightuq scenario check` and the
README's key reference all read it. A bad file raises `ScenarioError` with one line naming the file, the
key and what is allowed; what is allowed but probably not meant is `flightuq.scenario_warnings`'.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightuq.dynamics.aircraft import CALIBRATED_TURN_LAG_S, SUPPORTED_AIRCRAFT
from flightuq.errors import ScenarioError
from flightuq.fileio import read_toml
from flightuq.resources import bundled_dir

DEFAULT_SCENARIO = "paper"
__all__ = ["DEFAULT_SCENARIO", "Scenario", "ScenarioError", "load_scenario", "parse_scenario"]


# --------------------------------------------------------------------------------------------------
# Typed result


@dataclass(frozen=True)
class Aircraft:
    model: str
    altitude_m: float
    airspeed_mps: float
    bank_limit_deg: float


@dataclass(frozen=True)
class Timing:
    decision_interval_s: float
    fdm_rate_hz: float
    max_decisions: int


@dataclass(frozen=True)
class Start:
    lat_deg: tuple[float, float]
    lon_deg: tuple[float, float]
    heading_deg: tuple[float, float]
    # (0, 0): the box above; else a ring around the point (lat_deg, lon_deg), uniform over its area.
    radius_m: tuple[float, float] = (0.0, 0.0)

    @property
    def ring(self) -> bool:
        return self.radius_m[1] > 0.0


@dataclass(frozen=True)
class Action:
    max_heading_change_deg: float


@dataclass(frozen=True)
class Goal:
    line: str  # "meridian" (constant longitude) or "parallel" (constant latitude)
    at_deg: float
    direction: str  # west/east for a meridian, north/south for a parallel

    @property
    def heading_deg(self) -> float:
        """True heading that crosses the line in the goal direction."""
        return {"north": 0.0, "east": 90.0, "south": 180.0, "west": -90.0}[self.direction]


@dataclass(frozen=True)
class Detector:
    lat_deg: float
    lon_deg: float
    range_m: float


@dataclass(frozen=True)
class Reward:
    heading_scale_deg: float
    heading_weight: float
    success_bonus: float
    detection_penalty: float
    detection_penalty_charge: str  # "on_detection" or "expected" (p_d x penalty every decision)


@dataclass(frozen=True)
class Observation:
    distance_scale_m: float
    wind: bool  # append the wind relative to the aircraft (tailwind, wind to the right) / airspeed
    weather: bool = False  # append a weather radar: the nearest turbulence zones and cells
    weather_zones: int = 2  # how many zones the radar shows (K)


@dataclass(frozen=True)
class Wind:
    """A steady wind, drawn once per episode: each a fixed value or a [min, max] range (uniform)."""

    speed_mps: tuple[float, float]
    from_deg: tuple[float, float]  # true direction it blows from (meteorological), clockwise from north


@dataclass(frozen=True)
class Turbulence:
    severity: int  # MIL-F-8785C probability-of-exceedance level, 0 (none) to 7; see dynamics/weather.py


@dataclass(frozen=True)
class TurbulenceZone:
    lat_deg: float
    lon_deg: float
    radius_m: float
    severity: int


@dataclass(frozen=True)
class TurbulenceCell:
    """A turbulence disc drawn once per episode: each a fixed value or a [min, max] range (uniform; the
    severity uniform over the whole levels from min to max), present with `probability`."""

    lat_deg: tuple[float, float]
    lon_deg: tuple[float, float]
    radius_m: tuple[float, float]
    severity: tuple[int, int]
    probability: float


@dataclass(frozen=True)
class Kinematic:
    turn_model: str  # "coordinated" (bank-limited rate after a lag) or "uniform" (paper)
    turn_lag_s: float


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    aircraft: Aircraft
    timing: Timing
    start: Start
    action: Action
    goal: Goal
    detectors: tuple[Detector, ...]
    reward: Reward
    observation: Observation
    kinematic: Kinematic
    wind: Wind
    turbulence: Turbulence
    turbulence_zones: tuple[TurbulenceZone, ...] = ()
    turbulence_cells: tuple[TurbulenceCell, ...] = ()
    source: str = field(default="<built-in>", compare=False)

    def to_dict(self) -> dict[str, Any]:
        """Resolved scenario as plain TOML-able data (every key, defaults filled in)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for section in _SECTIONS:
            out[section] = {k: _plain(v) for k, v in vars(getattr(self, section)).items()}
        out["detectors"] = [vars(d).copy() for d in self.detectors]
        out["turbulence_zones"] = [vars(z).copy() for z in self.turbulence_zones]
        if self.turbulence_cells:  # only where there are any: older run files read back unchanged
            out["turbulence_cells"] = [
                {k: _plain(v) for k, v in vars(c).items()} for c in self.turbulence_cells
            ]
        return out


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


# --------------------------------------------------------------------------------------------------
# Schema: (key, kind, default, check, unit, doc). default=REQUIRED means the key must be present.

REQUIRED = object()


class _Calibrated:
    """Default of a key whose value is measured per aircraft (resolved once the aircraft is known)."""

    def __repr__(self) -> str:
        return "calibrated"


CALIBRATED = _Calibrated()
Check = Callable[[Any], str | None]  # returns what is allowed when the value is bad, else None


def _range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> Check:
    lo_s = "" if lo is None else (f"> {lo:g}" if lo_open else f">= {lo:g}")
    hi_s = "" if hi is None else f"<= {hi:g}"
    allowed = " and ".join(s for s in (lo_s, hi_s) if s)

    def check(v: Any) -> str | None:
        for x in v if isinstance(v, tuple) else (v,):
            if (lo is not None and (x <= lo if lo_open else x < lo)) or (hi is not None and x > hi):
                return allowed
        return None

    check.allowed = allowed  # type: ignore[attr-defined]
    return check


def _one_of(*options: str) -> Check:
    allowed = "one of " + ", ".join(options)

    def check(v: Any) -> str | None:
        return None if v in options else allowed

    check.allowed = allowed  # type: ignore[attr-defined]
    return check


def _ordered(inner: Check) -> Check:
    def check(v: tuple[float, float]) -> str | None:
        return inner(v) or (None if v[0] <= v[1] else "[min, max] with min <= max")

    check.allowed = f"{inner.allowed}, min <= max"  # type: ignore[attr-defined]
    return check


# Turbulence severity: the names pilots use, mapped onto MIL-F-8785C's probability-of-exceedance levels as
# JSBSim documents them (FGWinds: light 3, moderate 4, severe 6), or the level itself.
SEVERITY_LEVELS = {"none": 0, "light": 3, "moderate": 4, "severe": 6}
MAX_SEVERITY_LEVEL = 7


def _severity() -> Check:
    allowed = f"one of {', '.join(SEVERITY_LEVELS)} or a MIL-F-8785C level 0-{MAX_SEVERITY_LEVEL}"

    def check(v: Any) -> str | None:
        return None if 0 <= v <= MAX_SEVERITY_LEVEL else allowed

    check.allowed = allowed  # type: ignore[attr-defined]
    return check


def _severity_range() -> Check:
    inner = _severity()
    allowed = f"{inner.allowed} (or [min, max] of them, min <= max)"  # type: ignore[attr-defined]

    def check(v: tuple[int, int]) -> str | None:
        return None if inner(v[0]) is None and inner(v[1]) is None and v[0] <= v[1] else allowed

    check.allowed = allowed  # type: ignore[attr-defined]
    return check


@dataclass(frozen=True)
class Key:
    name: str
    # "float", "int", "str", "bool", "range" ([min, max] floats), "severity" (name or level), "severity_range"
    kind: str
    default: Any
    check: Check | None
    unit: str
    doc: str


_SCHEMA: dict[str, tuple[Key, ...]] = {
    "aircraft": (
        Key("model", "str", "c172p", _one_of(*SUPPORTED_AIRCRAFT), "", "JSBSim aircraft (JSBSim backend)"),
        Key("altitude_m", "float", 1524.0, _range(100.0, 12000.0), "m", "altitude held (MSL)"),
        Key("airspeed_mps", "float", 50.0, _range(0.0, 300.0, lo_open=True), "m/s", "true airspeed held"),
        Key("bank_limit_deg", "float", 30.0, _range(5.0, 60.0), "deg", "autopilot bank limit"),
    ),
    "timing": (
        Key("decision_interval_s", "float", 20.0, _range(0.0, 600.0, lo_open=True), "s", "time per decision"),
        Key("fdm_rate_hz", "float", 120.0, _range(30.0, 1000.0), "Hz", "JSBSim integration rate"),
        Key("max_decisions", "int", 800, _range(1, 1_000_000), "", "step limit (truncation)"),
    ),
    "start": (
        Key("lat_deg", "range", (0.0, 0.0), _ordered(_range(-89.0, 89.0)), "deg", "start latitude, uniform"),
        Key(
            "lon_deg", "range", (3.0, 3.0), _ordered(_range(-180.0, 180.0)), "deg", "start longitude, uniform"
        ),
        Key(
            "heading_deg",
            "range",
            (-180.0, 180.0),
            _ordered(_range(-180.0, 180.0)),
            "deg",
            "start true heading, uniform",
        ),
        Key(
            "radius_m",
            "range",
            (0.0, 0.0),
            _ordered(_range(0.0, 1_000_000.0)),
            "m",
            "> 0: start in a ring of these radii around the point lat_deg, lon_deg (uniform over its area, "
            "any bearing) instead of the box",
        ),
    ),
    "action": (
        Key(
            "max_heading_change_deg",
            "float",
            20.0,
            _range(0.0, 180.0, lo_open=True),
            "deg",
            "heading change for action ±1",
        ),
    ),
    "goal": (
        Key(
            "line", "str", "meridian", _one_of("meridian", "parallel"), "", "goal line of constant lon / lat"
        ),
        Key(
            "at_deg",
            "float",
            0.0,
            _range(-180.0, 180.0),
            "deg",
            "longitude (meridian) or latitude (parallel)",
        ),
        Key(
            "direction",
            "str",
            "west",
            _one_of("west", "east", "north", "south"),
            "",
            "crossing direction (west/east for a meridian, north/south for a parallel)",
        ),
    ),
    "reward": (
        Key(
            "heading_scale_deg",
            "float",
            60.0,
            _range(0.0, None, lo_open=True),
            "deg",
            "r = exp(-(h / scale)^2), h = heading off the goal direction",
        ),
        Key(
            "heading_weight",
            "float",
            1.0,
            _range(0.0, None),
            "",
            "the heading reward's weight: 1 the paper's, 0 switches the shaping off (sparse: terminal terms only)",
        ),
        Key("success_bonus", "float", 100.0, _range(0.0, None), "", "added once when the goal is crossed"),
        Key(
            "detection_penalty",
            "float",
            200.0,
            _range(0.0, None),
            "",
            "the cost of a detection (200: see why below)",
        ),
        Key(
            "detection_penalty_charge",
            "str",
            "expected",
            _one_of("on_detection", "expected"),
            "",
            "on_detection: the penalty once, on the decision detected; expected: p_d x penalty every "
            "decision (the same expected return, without the sampling noise)",
        ),
    ),
    "observation": (
        Key(
            "distance_scale_m",
            "float",
            100_000.0,
            _range(0.0, None, lo_open=True),
            "m",
            "distances in the observation are divided by this",
        ),
        Key(
            "wind",
            "bool",
            False,
            None,
            "",
            "also observe the wind: tailwind and wind to the right of the aircraft, / airspeed (2 columns)",
        ),
        Key(
            "weather",
            "bool",
            False,
            None,
            "",
            "also observe a weather radar: for the nearest weather_zones turbulence zones and cells, the distance "
            "to the edge, the bearing relative to the heading (sin, cos) and the severity (4 columns each)",
        ),
        Key(
            "weather_zones",
            "int",
            2,
            _range(1, 8),
            "",
            "how many zones the weather radar shows, nearest edge first; fewer present: padded (see "
            "flightuq.task.observation)",
        ),
    ),
    "kinematic": (
        Key(
            "turn_model",
            "str",
            "coordinated",
            _one_of("coordinated", "uniform"),
            "",
            "coordinated: bank-limited turn rate after a lag (matches JSBSim); uniform: the paper's "
            "constant rate over the whole interval",
        ),
        Key(
            "turn_lag_s",
            "float",
            CALIBRATED,
            _range(0.0, None),
            "s",
            "delay before the turn starts (coordinated); default: calibrated against JSBSim for the aircraft ("
            + ", ".join(f"{model} {lag:g} s" for model, lag in CALIBRATED_TURN_LAG_S.items())
            + ")",
        ),
    ),
    "wind": (
        Key(
            "speed_mps",
            "range",
            (0.0, 0.0),
            _ordered(_range(0.0)),
            "m/s",
            "steady wind speed, below the airspeed; [min, max]: uniform, drawn once per episode",
        ),
        Key(
            "from_deg",
            "range",
            (0.0, 0.0),
            _ordered(_range(0.0, 360.0)),
            "deg",
            "true direction the wind blows from (270 = a westerly); [min, max]: drawn once per episode",
        ),
    ),
    "turbulence": (
        Key(
            "severity",
            "severity",
            0,
            _severity(),
            "",
            "turbulence everywhere (MIL-F-8785C Dryden, JSBSim's milspec model); zones add to it",
        ),
    ),
}
MAX_ZONE_RADIUS_M = 1_000_000.0
_DETECTOR_SCHEMA: tuple[Key, ...] = (
    Key("lat_deg", "float", REQUIRED, _range(-90.0, 90.0), "deg", "detector latitude"),
    Key("lon_deg", "float", REQUIRED, _range(-180.0, 180.0), "deg", "detector longitude"),
    Key("range_m", "float", 10_000.0, _range(0.0, None, lo_open=True), "m", "p_d = exp(-(d / range)^2)"),
)
_ZONE_SCHEMA: tuple[Key, ...] = (
    Key("lat_deg", "float", REQUIRED, _range(-90.0, 90.0), "deg", "zone centre latitude"),
    Key("lon_deg", "float", REQUIRED, _range(-180.0, 180.0), "deg", "zone centre longitude"),
    # 1000 km: far larger than any flying area here, small enough to stay a zone (a radius past ~20,000 km
    # would cover the globe, and a geodesic circle that large is not what anyone meant).
    Key(
        "radius_m",
        "float",
        REQUIRED,
        _range(0.0, MAX_ZONE_RADIUS_M, lo_open=True),
        "m",
        "zone radius (geodesic)",
    ),
    Key(
        "severity",
        "severity",
        REQUIRED,
        _severity(),
        "",
        "turbulence inside the zone; where zones overlap, or a zone lies in [turbulence], the most severe wins",
    ),
)
_CELL_SCHEMA: tuple[Key, ...] = (
    Key("lat_deg", "range", REQUIRED, _ordered(_range(-90.0, 90.0)), "deg", "cell centre latitude, uniform"),
    Key(
        "lon_deg", "range", REQUIRED, _ordered(_range(-180.0, 180.0)), "deg", "cell centre longitude, uniform"
    ),
    Key(
        "radius_m",
        "range",
        REQUIRED,
        _ordered(_range(0.0, None, lo_open=True)),
        "m",
        "cell radius (geodesic), uniform",
    ),
    Key(
        "severity",
        "severity_range",
        REQUIRED,
        _severity_range(),
        "",
        "turbulence inside the cell, uniform over the levels from min to max; the most severe of every zone, "
        "cell and [turbulence] wins",
    ),
    Key(
        "probability",
        "float",
        1.0,
        _range(0.0, 1.0, lo_open=True),
        "",
        "chance the cell is there in an episode (several cells with probabilities: a drawn number of cells)",
    ),
)
_SECTIONS = tuple(_SCHEMA)
_SECTION_TYPES = {
    "aircraft": Aircraft,
    "timing": Timing,
    "start": Start,
    "action": Action,
    "goal": Goal,
    "reward": Reward,
    "observation": Observation,
    "kinematic": Kinematic,
    "wind": Wind,
    "turbulence": Turbulence,
}


def schema() -> dict[str, tuple[Key, ...]]:
    """Every section's keys, plus ``detectors``, ``turbulence_zones`` and ``turbulence_cells`` (arrays of
    tables), for documentation."""
    return {
        **_SCHEMA,
        "detectors": _DETECTOR_SCHEMA,
        "turbulence_zones": _ZONE_SCHEMA,
        "turbulence_cells": _CELL_SCHEMA,
    }


# --------------------------------------------------------------------------------------------------
# Loading


def bundled_scenarios() -> list[str]:
    return sorted(p.stem for p in bundled_dir("scenarios").glob("*.toml"))


def resolve_path(name_or_path: str | Path) -> Path:
    """A bundled scenario name ("paper") or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path(".") or p.exists():
        if p.is_dir():
            raise ScenarioError(
                f"{p}: is a folder; allowed: a scenario file (.toml) or a bundled name ({', '.join(bundled_scenarios())})"
            )
        if not p.is_file():
            raise ScenarioError(f"{p}: no such scenario file" if not p.exists() else f"{p}: not a file")
        return p
    bundled = bundled_dir("scenarios") / f"{name_or_path}.toml"
    if not bundled.is_file():
        raise ScenarioError(
            f"{name_or_path}: unknown scenario; bundled ones are {', '.join(bundled_scenarios())} "
            "(or give a path to a .toml file)"
        )
    return bundled


def load_scenario(name_or_path: str | Path | Scenario = DEFAULT_SCENARIO) -> Scenario:
    """Read and validate a scenario. Raises `ScenarioError` with a one-line message on bad input."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    path = resolve_path(name_or_path)
    data = read_toml(path, error=ScenarioError)  # unreadable, not UTF-8, not TOML: one line naming the file
    return parse_scenario(data, source=str(path), default_name=path.stem)


def parse_scenario(data: dict[str, Any], *, source: str = "<dict>", default_name: str = "custom") -> Scenario:
    """Validate already-parsed TOML data into a `Scenario`."""
    # One pass over the file (over 80 lines): the checks that span sections (wind against airspeed, the goal
    # against the start) need every section parsed first, and each failure names its key in the same way.

    def fail(key: str, allowed: str, value: Any = None, *, show_value: bool = True) -> None:
        got = f" (got {value!r})" if show_value else ""
        raise ScenarioError(f"{source}: key '{key}': {allowed}{got}")

    top_keys = {"name", "description", "detectors", "turbulence_zones", "turbulence_cells", *_SECTIONS}
    for k in data:
        if k not in top_keys:
            fail(
                k, "unknown key; allowed top-level keys are " + ", ".join(sorted(top_keys)), show_value=False
            )
    name = data.get("name", default_name)
    description = data.get("description", "")
    for k, v in (("name", name), ("description", description)):
        if not isinstance(v, str):
            fail(k, "must be a string", v)

    sections: dict[str, Any] = {}
    for section, keys in _SCHEMA.items():
        raw = data.get(section, {})
        if not isinstance(raw, dict):
            fail(section, "must be a table ([" + section + "])", raw)
        sections[section] = _SECTION_TYPES[section](**_parse_table(raw, keys, section, fail))

    raw_detectors = data.get("detectors")
    if raw_detectors is None:
        fail("detectors", "required: at least one [[detectors]] table", show_value=False)
    if not isinstance(raw_detectors, list) or not all(isinstance(d, dict) for d in raw_detectors):
        fail("detectors", "must be an array of tables ([[detectors]])", raw_detectors)
    if not raw_detectors:
        fail("detectors", "at least one detector is required", show_value=False)
    detectors = tuple(
        Detector(**_parse_table(d, _DETECTOR_SCHEMA, f"detectors[{i}]", fail))
        for i, d in enumerate(raw_detectors)
    )

    if sections["kinematic"].turn_lag_s is CALIBRATED:
        lag = CALIBRATED_TURN_LAG_S[sections["aircraft"].model]
        sections["kinematic"] = Kinematic(sections["kinematic"].turn_model, lag)
    zones = _parse_tables(data, "turbulence_zones", _ZONE_SCHEMA, TurbulenceZone, fail)
    cells = _parse_tables(data, "turbulence_cells", _CELL_SCHEMA, TurbulenceCell, fail)
    wind: Wind = sections["wind"]
    airspeed = sections["aircraft"].airspeed_mps
    if wind.speed_mps[1] >= airspeed:
        fail(
            "wind.speed_mps",
            f"must be below aircraft.airspeed_mps = {airspeed:g} (the aircraft could not make way against it)",
            wind.speed_mps[1],
        )

    goal: Goal = sections["goal"]
    allowed_dirs = ("west", "east") if goal.line == "meridian" else ("north", "south")
    if goal.direction not in allowed_dirs:
        fail(
            "goal.direction", f"for a {goal.line} goal line one of {', '.join(allowed_dirs)}", goal.direction
        )
    if goal.line == "parallel" and abs(goal.at_deg) > 89.0:
        fail("goal.at_deg", "a parallel goal line needs a latitude within ±89", goal.at_deg)
    start: Start = sections["start"]
    if start.ring and (start.lat_deg[0] != start.lat_deg[1] or start.lon_deg[0] != start.lon_deg[1]):
        fail(
            "start.radius_m",
            "a ring is drawn around one point: give lat_deg and lon_deg as numbers, not ranges",
            list(start.radius_m),
        )
    if max(degrees_ahead_of_goal(start, goal)) <= 0.0:
        fail(
            "start",
            f"the start box lies on or past the goal line ({goal.line} at {goal.at_deg:g}°, crossed going "
            f"{goal.direction}): every episode would succeed at its first decision; start before the line",
            show_value=False,
        )
    return Scenario(
        name=name,
        description=description,
        detectors=detectors,
        turbulence_zones=zones,
        turbulence_cells=cells,
        source=source,
        **sections,
    )


def degrees_ahead_of_goal(start: Start, goal: Goal) -> list[float]:
    """Degrees still to fly to the goal line from the start box's two edges (<= 0: on or past it)."""
    if goal.line == "meridian":
        sign = 1.0 if goal.direction == "west" else -1.0
        return [sign * ((lon - goal.at_deg + 180.0) % 360.0 - 180.0) for lon in start.lon_deg]
    sign = 1.0 if goal.direction == "south" else -1.0
    return [sign * (lat - goal.at_deg) for lat in start.lat_deg]


def _parse_tables(
    data: dict[str, Any],
    name: str,
    keys: tuple[Key, ...],
    make: Callable[..., Any],
    fail: Callable[..., None],
) -> tuple[Any, ...]:
    """The optional array of tables `[[name]]`, each table checked against `keys` and made with `make`."""
    raw = data.get(name, [])
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        fail(name, f"must be an array of tables ([[{name}]])", raw)
    return tuple(make(**_parse_table(t, keys, f"{name}[{i}]", fail)) for i, t in enumerate(raw))


def _parse_table(raw: dict[str, Any], keys: tuple[Key, ...], prefix: str, fail: Callable[..., None]) -> dict:
    known = {k.name: k for k in keys}
    for k in raw:
        if k not in known:
            fail(f"{prefix}.{k}", "unknown key; allowed: " + ", ".join(known), show_value=False)
    out: dict[str, Any] = {}
    for key in keys:
        full = f"{prefix}.{key.name}"
        if key.name not in raw:
            if key.default is REQUIRED:
                fail(full, f"required ({key.doc})", show_value=False)
            out[key.name] = key.default
            continue
        value = _coerce(raw[key.name], key, full, fail)
        if key.check is not None and (allowed := key.check(value)) is not None:
            fail(
                full,
                f"must be {allowed}",
                value,
            )
        out[key.name] = value
    return out


def _coerce(v: Any, key: Key, full: str, fail: Callable[..., None]) -> Any:
    def number(x: Any, what: str) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            fail(full, f"must be {what}", x)
        if not math.isfinite(x):
            fail(full, "must be a finite number", x)
        return float(x)

    if key.kind == "float":
        return number(v, "a number")
    if key.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            fail(full, "must be an integer", v)
        return int(v)
    if key.kind == "str":
        if not isinstance(v, str):
            fail(full, "must be a string", v)
        return v
    if key.kind == "bool":
        if not isinstance(v, bool):
            fail(full, "must be true or false", v)
        return v
    if key.kind == "severity":
        if isinstance(v, str) and v in SEVERITY_LEVELS:
            return SEVERITY_LEVELS[v]
        if isinstance(v, int) and not isinstance(v, bool):
            return v  # the range is the key's check
        fail(full, f"must be {key.check.allowed}", v)  # type: ignore[union-attr]
    if key.kind == "severity_range":
        one = Key(key.name, "severity", key.default, _severity(), key.unit, key.doc)
        pair = v if isinstance(v, list) and len(v) == 2 else [v, v]
        return tuple(_coerce(x, one, full, fail) for x in pair)
    if key.kind == "range":
        if isinstance(v, int | float) and not isinstance(v, bool):
            x = number(v, "a number or [min, max]")
            return (x, x)
        if not isinstance(v, list) or len(v) != 2:
            fail(full, "must be a number or [min, max]", v)
        return (number(v[0], "[min, max] numbers"), number(v[1], "[min, max] numbers"))
    raise AssertionError(key.kind)
