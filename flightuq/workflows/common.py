"""Pieces every workflow shares: run folders, recording options, and opening a flight recorder."""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightuq.arguments import unwritable
from flightuq.errors import ConfigError
from flightuq.registration import BACKENDS
from flightuq.run_files import parse_run_scenario
from flightuq.scenario import Scenario, load_scenario


@dataclass
class RecordingOptions:
    """`record`: write an .rrd into the run folder; `connect`: also stream to a running viewer at this URL
    ("default" for the default address); `spawn`: start a viewer and stream to it."""

    record: bool = True
    connect: str | None = None
    spawn: bool = False

    @property
    def wanted(self) -> bool:
        return self.record or self.connect is not None or self.spawn

    def check(self) -> None:
        """ConfigError for a bad viewer URL, no viewer listening there, or a bad FLIGHTUQ_RECORDER_PROCESS,
        before a command does any work (a viewer --rerun-spawn cannot start is found when the recorder
        opens; the command line then removes the output folder it made)."""
        if not self.wanted:
            return
        from flightuq.recording.transport.placement import default_offload
        from flightuq.recording.transport.viewers import live_viewers

        if self.connect is not None:
            live_viewers(self.connect_url(), spawn=False, spawn_port=0)
        default_offload()

    def connect_url(self) -> str | None:
        if self.connect is None:
            return None
        from flightuq.recording import DEFAULT_CONNECT_URL, check_connect_url

        return DEFAULT_CONNECT_URL if self.connect == "default" else check_connect_url(self.connect)


_made: list[Path] = []  # the folders `run_folder` made (the outermost new one), for `discard_empty_folders`


def run_folder(out: Path | None, command: str) -> Path:
    """`out`, or runs/<command>-<time>; created."""
    folder = out if out is not None else Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    check_out_folder(folder)
    outermost = next((p for p in reversed((folder, *folder.parents)) if not p.exists()), None)
    folder.mkdir(parents=True, exist_ok=True)
    if outermost is not None:
        _made.append(outermost)
    return folder


@contextlib.contextmanager
def no_empty_folders_on_error() -> Iterator[None]:
    """Around a command: if it fails, the folders `run_folder` made for it that are still empty go (with
    their new parents), so a refused command leaves nothing behind."""
    _made.clear()
    try:
        yield
    except BaseException:
        discard_empty_folders()
        raise
    finally:
        _made.clear()


def discard_empty_folders() -> None:
    """Remove the folders `run_folder` made that are still empty, deepest first (a folder holding what the
    command wrote stays)."""
    while _made:
        top = _made.pop()
        for folder in sorted((p for p in (top, *top.rglob("*")) if p.is_dir()), key=lambda p: -len(p.parts)):
            with contextlib.suppress(OSError):  # not empty
                folder.rmdir()


def check_out_folder(folder: Path, option: str = "--out") -> None:
    """ConfigError unless `folder` is a folder or can become one and can be written (the command line
    checks the same as it parses; this covers the Python API and default folders)."""
    for part in (folder, *folder.parents):
        if part.exists() and not part.is_dir():
            raise ConfigError(f"{option} {folder}: {part} is a file; allowed: a folder (new or existing)")
    if problem := unwritable(folder):
        raise ConfigError(f"{option} {folder}: {problem}")


def viewer_hint(recording: Path) -> str:
    """The command that opens `recording` here: `rerun` if it is on PATH, else the one installed beside
    this Python (a virtualenv's bin/, which is not on PATH unless activated)."""
    if shutil.which("rerun"):
        return f"rerun {recording}"
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file():
        shown = os.path.relpath(beside) if beside.is_relative_to(Path.cwd()) else str(beside)
        return f"{shown} {recording}"
    return f"{sys.executable} -m rerun {recording}"


def check_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ConfigError(f"--backend {backend}: must be one of {', '.join(sorted(BACKENDS))}")
    return BACKENDS[backend]


def check_episodes(episodes: int, option: str = "--episodes") -> None:
    if episodes < 1:
        raise ConfigError(f"{option} {episodes}: must be at least 1")


def open_recorder(
    kind: str, recording: RecordingOptions, folder: Path, file_name: str, *, label: str, scenario: Any
) -> Any:
    """A `FlightRecorder` or `CompareRecorder` (kind "flight" | "compare") as the options ask, or None."""
    if not recording.wanted:
        return None
    from flightuq.recording import CompareRecorder, FlightRecorder

    cls = CompareRecorder if kind == "compare" else FlightRecorder
    return cls(
        folder / file_name if recording.record else None,
        recording_id=f"{label}-{folder.name}",
        scenario=scenario,
        connect=recording.connect_url(),
        spawn=recording.spawn,
    )


def run_scenario(agent: Any, override: str | None) -> Scenario:
    """`override` if given, else the scenario the run trained on; its observation must fit the agent (a
    message names --scenario only where the user gave it)."""
    from flightuq.controllers.agent import check_scenario_fits

    if override is not None:
        scenario = load_scenario(override)
    elif agent.scenario is not None:
        scenario = parse_run_scenario(agent.scenario, agent.source.parent)
    else:
        raise ConfigError(
            f"{agent.source.parent}: the run records no scenario; give --scenario (bundled name or .toml path)"
        )
    check_scenario_fits(agent, scenario, "--scenario" if override is not None else "the run's own scenario")
    return scenario


def controller_on_scenario(spec: str, scenario: str | None) -> tuple[Any, Scenario]:
    """(controller, scenario) for `--controller spec` and `--scenario scenario`: a built-in controller
    flies `scenario` (default: paper); a run folder or checkpoint flies `scenario` if given, else the
    scenario the run trained on, as `evaluate` and `deploy` do."""
    from flightuq.controllers import BUILT_IN, load_controller
    from flightuq.scenario import DEFAULT_SCENARIO

    if spec in BUILT_IN:
        flown = load_scenario(DEFAULT_SCENARIO if scenario is None else scenario)
        return load_controller(spec, flown), flown
    from flightuq.controllers.agent import AgentController
    from flightuq.controllers.loading import load_run_agent

    agent = load_run_agent(spec)
    return AgentController(agent), run_scenario(agent, scenario)
