"""Reference tables generated from the code, so the README cannot drift from it (tests compare them)."""

from __future__ import annotations

from flightuq.scenario import CALIBRATED, REQUIRED, Key, schema
from flightuq.task.observation import __doc__ as observation_doc


def scenario_reference() -> str:
    """Markdown table of every scenario key: section, key, type, unit, default, allowed, meaning."""
    rows = ["| section | key | type | unit | default | allowed | meaning |", "|---|---|---|---|---|---|---|"]
    for section, keys in schema().items():
        for key in keys:
            default = (
                "required"
                if key.default is REQUIRED
                else "calibrated"
                if key.default is CALIBRATED
                else _show(key.default)
            )
            rows.append(
                f"| `[{'[' + section + ']' if section in _ARRAYS else section}]` | `{key.name}` | "
                f"{key.kind} | {key.unit or '-'} | {default} | {_allowed(key)} | {key.doc} |"
            )
    return "\n".join(rows)


def observation_reference() -> str:
    """The observation table from `flightuq.task.observation`'s docstring."""
    assert observation_doc is not None
    return "\n".join(line for line in observation_doc.splitlines() if line.startswith("|"))


_ARRAYS = ("detectors", "turbulence_zones", "turbulence_cells")  # arrays of tables: [[name]]


def _show(v: object) -> str:
    if isinstance(v, bool):
        return f"`{str(v).lower()}`"
    if isinstance(v, tuple):
        return f"`[{v[0]:g}, {v[1]:g}]`" if v[0] != v[1] else f"`{v[0]:g}`"
    if isinstance(v, float):
        return f"`{v:g}`"
    return f'`"{v}"`' if isinstance(v, str) else f"`{v}`"


def _allowed(key: Key) -> str:
    return "-" if key.check is None else key.check.allowed  # type: ignore[attr-defined]
