"""A shift's scenario: a bundled scenario (or .toml) with some of its keys changed, validated as a file is."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from flightuq.scenario import Scenario, load_scenario, parse_scenario

if TYPE_CHECKING:  # the design validates shifts with this module
    from flightuq.study.safety.design import Shift


def merged(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """`base` with `changes` laid over it: tables merge key by key, anything else (arrays of tables such as
    detectors included) is replaced."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            out[key] = merged(base[key], value)
        else:
            out[key] = value
    return out


def shift_scenario(shift: Shift) -> Scenario:
    """The scenario flown on `shift`, named after it (a bad change raises the scenario's one-line error)."""
    base = load_scenario(shift.scenario)
    if not shift.changes:
        return base
    data = merged(base.to_dict(), {**shift.changes, "name": shift.name})
    return parse_scenario(data, source=f"{shift.scenario} with set", default_name=shift.name)
