"""Sweep configs: a TOML file naming a grid of training runs, expanded into one `RunSpec` per run.

    [sweep]                      name = "..." (optional)
    [train]                      options of every run: TrainConfig / AgentConfig field names
    [grid]                       lists; the runs are their product (seed and scenario are keys like any)
    [[group]]                    optional further grids: name, train = {...} (over [train]),
                                 grid = {...} (over [grid]); without groups the top grid is group "main"
    [study]                      read by `flightuq reproduce` only (see `settings`)

Keys are field names, not flags, so a config does not depend on how `flightuq train` spells its options.
Every bad key or value raises `ConfigError` with one line naming the file, the key and what is allowed,
before anything is written.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightuq.agent.config import AgentConfig, FieldError, TrainConfig, with_backend
from flightuq.errors import ConfigError, FlightUQError
from flightuq.fileio import read_text

MAIN_GROUP = "main"
TOP_KEYS = ("sweep", "train", "grid", "group", "study")
GROUP_KEYS = ("name", "train", "grid")
# The sweep draws its own progress bar; each run's would interleave with it.
FORCED = {"progress": False}


@dataclass(frozen=True)
class RunSpec:
    """One planned run: `group/name` is its folder under the sweep's runs/."""

    group: str
    name: str
    config: TrainConfig

    @property
    def key(self) -> str:
        return f"{self.group}/{self.name}"

    def to_dict(self) -> dict[str, Any]:
        return {"group": self.group, "name": self.name, "config": self.config.to_dict()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        return cls(data["group"], data["name"], TrainConfig.from_dict(data["config"]))


@dataclass(frozen=True)
class SweepPlan:
    source: Path
    name: str
    runs: tuple[RunSpec, ...]
    study: dict[str, Any]
    text: str  # the config file as read, kept in the sweep folder


def field_types() -> dict[str, Any]:
    """Type hint of every key a [train] or [grid] table may hold."""
    hints: dict[str, Any] = {}
    for cls in (TrainConfig, AgentConfig):
        cls_hints = typing.get_type_hints(cls)
        hints.update({f.name: cls_hints[f.name] for f in dataclasses.fields(cls) if f.name != "agent"})
    return hints


def load_plan(path: str | Path) -> SweepPlan:
    """Read and expand a sweep config (module docstring). Raises ConfigError on any bad key or value."""
    path = Path(path)
    text = read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    return parse_plan(data, path, text)


def parse_plan(data: dict[str, Any], source: Path, text: str = "") -> SweepPlan:
    fail = _failer(source)
    _known_keys(data, TOP_KEYS, "", fail)
    if not any(data.get(k) for k in ("train", "grid", "group")):
        # An empty file would train one run of every default (200 000 steps): surely not what was meant.
        fail("[train], [grid] or [[group]]", "none given; a sweep needs at least one (see docs/study.md)")
    sweep = _table(data, "sweep", "", fail)
    _known_keys(sweep, ("name",), "sweep.", fail)
    hints = field_types()
    base = _options(_table(data, "train", "", fail), hints, "train.", fail)
    top_grid = _grid(_table(data, "grid", "", fail), hints, "grid.", fail)
    groups = data.get("group", [])
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        fail("group", "must be an array of tables ([[group]])")
    if not groups:
        groups = [{"name": MAIN_GROUP}]
    runs: list[RunSpec] = []
    seen: set[str] = set()
    for i, group in enumerate(groups):
        where = f"group[{i}]."
        _known_keys(group, GROUP_KEYS, where, fail)
        name = group.get("name")
        if not isinstance(name, str) or not name or not _safe(name):
            fail(f"{where}name", "must be a non-empty name of letters, digits, '-', '_' or '.'")
        if name in seen:
            fail(f"{where}name", f"{name!r} is used by two groups")
        seen.add(name)
        options = {**base, **_options(_table(group, "train", where, fail), hints, f"{where}train.", fail)}
        grid = {**top_grid, **_grid(_table(group, "grid", where, fail), hints, f"{where}grid.", fail)}
        runs.extend(_expand(name, options, grid, fail))
    _check_scenarios(runs, fail)
    study = _table(data, "study", "", fail)
    return SweepPlan(source, str(sweep.get("name", source.stem)), tuple(runs), study, text)


def build_config(options: dict[str, Any]) -> TrainConfig:
    """The validated TrainConfig of field-name options (keys checked by `field_types` already)."""
    agent_names = {f.name for f in dataclasses.fields(AgentConfig)}
    options = {**options, **FORCED}
    agent = {k: v for k, v in options.items() if k in agent_names}
    train = {k: v for k, v in options.items() if k not in agent_names}
    # The backend key sets the env id as --backend does (and an env_id key the backend).
    config = with_backend(TrainConfig(**train, agent=AgentConfig(**agent)), set(train))
    return config.with_backend_resolved().validate()


def _expand(group: str, options: dict[str, Any], grid: dict[str, list[Any]], fail: Any) -> list[RunSpec]:
    keys = list(grid)
    runs = []
    names: set[str] = set()
    for values in itertools.product(*(grid[k] for k in keys)):
        chosen = dict(zip(keys, values, strict=True))
        name = ",".join(f"{k}={_shown(k, v)}" for k, v in chosen.items()) or "run"
        if name in names:
            fail(f"grid.{keys[0]}", f"two values give the same run name {name!r}")
        names.add(name)
        try:
            config = build_config({**options, **chosen})
        except FieldError as e:  # named by its key in this file, not by train's flag for it
            table = "grid" if e.field in chosen else "train"
            fail(f"{table}.{e.field}", f"{e.allowed} (got {e.value!r}; run {group}/{name})")
        except FlightUQError as e:
            fail(f"run {group}/{name}", str(e))
        runs.append(RunSpec(group, name, config))
    return runs


def _check_scenarios(runs: list[RunSpec], fail: Any) -> None:
    from flightuq.scenario import load_scenario

    for name in sorted({r.config.scenario for r in runs if r.config.env_id.startswith("flightuq/")}):
        try:
            load_scenario(name)
        except FlightUQError as e:
            fail("scenario", str(e))


def _options(table: dict[str, Any], hints: dict[str, Any], where: str, fail: Any) -> dict[str, Any]:
    return {k: _coerce(v, _hint(k, hints, where, fail), f"{where}{k}", fail) for k, v in table.items()}


def _grid(table: dict[str, Any], hints: dict[str, Any], where: str, fail: Any) -> dict[str, list[Any]]:
    out = {}
    for k, values in table.items():
        hint = _hint(k, hints, where, fail)
        if not isinstance(values, list) or not values:
            fail(f"{where}{k}", "must be a non-empty list of values (the grid's axis)")
        out[k] = [_coerce(v, hint, f"{where}{k}", fail) for v in values]
    return out


def _hint(key: str, hints: dict[str, Any], where: str, fail: Any) -> Any:
    if key in hints:
        return hints[key]
    close = difflib.get_close_matches(key, list(hints), n=1)
    fail(
        f"{where}{key}",
        "unknown key"
        + (f" (did you mean {close[0]}?)" if close else "")
        + "; keys are TrainConfig / AgentConfig field names, e.g. lambda_e, total_steps, seed, scenario",
    )


def _coerce(value: Any, hint: Any, where: str, fail: Any) -> Any:
    """`value` as the field's type (TOML ints are accepted for floats, arrays for tuples)."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):  # X | None: TOML has no null
        hint = next(t for t in typing.get_args(hint) if t is not type(None))
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0]
        if not isinstance(value, list):
            fail(where, f"must be a list of {inner.__name__} (got {value!r})")
        return tuple(_coerce(v, inner, where, fail) for v in value)
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, int | float) and not isinstance(value, bool),
        str: isinstance(value, str),
    }.get(hint, False)
    if not ok:
        fail(where, f"must be {_type_name(hint)} (got {value!r})")
    return float(value) if hint is float else value


def _table(data: dict[str, Any], key: str, where: str, fail: Any) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        fail(f"{where}{key}", "must be a table")
    return value


def _known_keys(data: dict[str, Any], allowed: tuple[str, ...], where: str, fail: Any) -> None:
    for k in data:
        if k not in allowed:
            fail(f"{where}{k}", f"unknown key; allowed: {', '.join(allowed)}")


def _failer(source: Path) -> Any:
    def fail(key: str, what: str) -> typing.NoReturn:
        raise ConfigError(f"{source}: {key}: {what}")

    return fail


def _shown(key: str, value: Any) -> str:
    if key == "scenario":
        # A file's stem; a bundled name as it is (Path("sparse-0.5").stem would cut it to "sparse-0").
        return Path(value).stem if value.endswith(".toml") else value.replace("/", "-")
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):
        return "-".join(map(str, value))
    return str(value).replace("/", "-")  # one folder per run


def _safe(name: str) -> bool:
    return all(c.isalnum() or c in "-_." for c in name) and not name.startswith(".")


def _type_name(hint: Any) -> str:
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(hint, str(hint))
