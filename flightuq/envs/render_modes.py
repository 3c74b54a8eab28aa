"""The env's render modes and their options: `open_view(render_mode, render_options, scenario)`.

- `"rgb_array"`: `render()` returns a top-down frame, (height, width, 3) uint8 (`render.TopDownView`).
  Options: `width`, `height` (pixels, 16 to 4096; default 400 x 400).
- `"rerun"`: each state is streamed to a Rerun recording as the env steps (`live.LiveRecording`);
  `render()` returns None. Options: `path` (an .rrd file to write), `connect` (a viewer URL, HOST:PORT or
  PORT), `spawn` (start a viewer); with none of these, `spawn=True`. `recording_id` (default: a fresh
  random id, so two runs are two recordings in one viewer), `controller` (who flies, the name the
  recording colours the track by; default "policy").

A mode reads its own options and ignores the other's, so one `gymnasium.make` spec can be re-made in
either mode (as `check_env` does). A view is told what the env reports: `reset(info)`, `step(info, reward)`.
"""

from __future__ import annotations

from os import PathLike
from typing import Any, Protocol

import numpy as np

from flightuq.errors import ConfigError
from flightuq.scenario import Scenario

RENDER_MODES = ("rgb_array", "rerun")
RENDER_FPS = 30  # frames per second of a video of the decisions (one frame per decision: 20 s of flight)
FRAME_OPTIONS: dict[str, Any] = {"width": 400, "height": 400}
RERUN_OPTIONS: dict[str, Any] = {
    "path": None,
    "connect": None,
    "spawn": None,
    "recording_id": None,
    "controller": "policy",
}
MIN_SIZE, MAX_SIZE = 16, 4096


class View(Protocol):
    def reset(self, info: dict[str, Any]) -> None: ...

    def step(self, info: dict[str, Any], reward: float) -> None: ...

    def render(self) -> np.ndarray | None: ...

    def close(self) -> None: ...


def open_view(mode: str | None, options: dict[str, Any] | None, scenario: Scenario) -> View | None:
    """The view that serves `mode` (None for no rendering). Raises ConfigError for a bad mode or option."""
    if mode is not None and mode not in RENDER_MODES:
        allowed = ", ".join(repr(m) for m in (None, *RENDER_MODES))
        raise ConfigError(f"render_mode {mode!r}: unknown; allowed: {allowed}")
    given = dict(options or {})
    if unknown := set(given) - set(FRAME_OPTIONS) - set(RERUN_OPTIONS):
        allowed = ", ".join((*FRAME_OPTIONS, *RERUN_OPTIONS))
        raise ConfigError(f"render_options {sorted(unknown)}: unknown; allowed: {allowed}")
    if mode == "rgb_array":
        from flightuq.envs.render import TopDownView

        size = {key: _size(key, given.get(key, default)) for key, default in FRAME_OPTIONS.items()}
        return TopDownView(scenario, size["width"], size["height"])
    if mode == "rerun":
        from flightuq.envs.live import LiveRecording

        return LiveRecording(scenario, **_rerun_options(given))
    return None


def _size(key: str, value: Any) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not MIN_SIZE <= value <= MAX_SIZE
    ):
        raise ConfigError(
            f"render_options['{key}']: {value!r}; allowed: a whole number of pixels from {MIN_SIZE} to {MAX_SIZE}"
        )
    return int(value)


def _rerun_options(given: dict[str, Any]) -> dict[str, Any]:
    out = {key: given.get(key, default) for key, default in RERUN_OPTIONS.items()}
    checks = {
        "path": (out["path"] is None or isinstance(out["path"], str | PathLike), "a file path or None"),
        "connect": (out["connect"] is None or isinstance(out["connect"], str | int), "a viewer URL or None"),
        "spawn": (out["spawn"] is None or isinstance(out["spawn"], bool), "True, False or None"),
        "recording_id": (
            out["recording_id"] is None or isinstance(out["recording_id"], str),
            "a string or None",
        ),
        "controller": (isinstance(out["controller"], str) and out["controller"] != "", "a non-empty string"),
    }
    for key, (ok, allowed) in checks.items():
        if not ok:
            raise ConfigError(f"render_options['{key}']: {out[key]!r}; allowed: {allowed}")
    if out["connect"] is not None:
        out["connect"] = str(out["connect"])
    if out["spawn"] is None:  # no sink named: show it live, as a "human" mode would
        out["spawn"] = out["path"] is None and out["connect"] is None
    return out
