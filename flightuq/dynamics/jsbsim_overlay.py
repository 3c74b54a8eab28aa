"""Attach flightuq's autopilot to a stock JSBSim aircraft without copying the aircraft into the project.

The stock aircraft XML is read from the installed `jsbsim` package at run time and an overlay of it is
written into a cache folder: the same file with flightuq's `<system>` elements added, the stock top-level
`<output>` and `<input>` elements removed (they write CSV files or open TCP/UDP sockets, e.g. the 737's
input ports) and every other file reference pointed back at the stock folder. JSBSim then loads the overlay as if it were the aircraft.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import jsbsim

from flightuq.dynamics.aircraft import SUPPORTED_AIRCRAFT
from flightuq.errors import ScenarioError
from flightuq.fileio import atomic_write
from flightuq.resources import bundled_dir

AUTOPILOT_SYSTEM = "flightuq_autopilot"
# Bump when `overlay_xml` changes what it writes, so cached overlays of older code are not reused.
OVERLAY_FORMAT = b"2"
# Elements whose `file` attribute JSBSim resolves against the aircraft's own folder first.
_FILE_ELEMENTS = ("system", "autopilot", "flight_control")


@dataclass(frozen=True)
class ModelPaths:
    """Where JSBSim finds an overlaid aircraft: pass these to FGFDMExec before `load_model(model)`."""

    model: str
    root_dir: Path
    aircraft_dir: Path  # holds <model>/<model>.xml (the overlay)
    engine_dir: Path
    systems_dir: Path


def cache_dir() -> Path:
    """flightuq's cache: $FLIGHTUQ_CACHE_DIR, else $XDG_CACHE_HOME/flightuq, else ~/.cache/flightuq."""
    if env := os.environ.get("FLIGHTUQ_CACHE_DIR"):
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "flightuq"


def check_model(model: str) -> None:
    """Raise `ScenarioError` for an aircraft flightuq has no autopilot gains for."""
    if model not in SUPPORTED_AIRCRAFT:
        raise ScenarioError(
            f"aircraft.model: '{model}' is not supported by the JSBSim backend; supported: "
            + ", ".join(SUPPORTED_AIRCRAFT)
        )


def systems_dir() -> Path:
    """The project's own JSBSim system files (autopilot, per-aircraft gains)."""
    return bundled_dir("aircraft") / "systems"


def prepare_model(model: str) -> ModelPaths:
    """Write (or reuse) the overlay of stock `model` and return the paths JSBSim needs."""
    check_model(model)
    root = Path(jsbsim.get_default_root_dir())
    stock_dir = root / "aircraft" / model
    stock_xml = (stock_dir / f"{model}.xml").read_bytes()
    ours = systems_dir()
    gains = ours / f"flightuq_gains_{model}.xml"
    if not gains.is_file():
        raise ScenarioError(f"aircraft.model: '{model}' has no gains file {gains}")
    # The overlay depends on the stock file, our files and where both live: key the cache on all of them.
    key = hashlib.sha256()
    for part in (
        OVERLAY_FORMAT,
        stock_xml,
        str(stock_dir).encode(),
        str(ours).encode(),
        jsbsim.__version__.encode(),
    ):
        key.update(part + b"\0")
    for f in sorted(ours.glob("*.xml")):
        key.update(f.read_bytes() + b"\0")
    name = key.hexdigest()[:16]
    aircraft_dir = cache_dir() / "jsbsim" / name
    target = aircraft_dir / model / f"{model}.xml"
    if not target.is_file():
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError:  # read-only home: fall back to the temp folder
            aircraft_dir = (
                Path(tempfile.gettempdir()) / f"flightuq-{os.getuid() if hasattr(os, 'getuid') else 0}" / name
            )
            target = aircraft_dir / model / f"{model}.xml"
            target.parent.mkdir(parents=True, exist_ok=True)
    if not target.is_file():
        text = overlay_xml(stock_xml, stock_dir, target.parent, [gains, ours / f"{AUTOPILOT_SYSTEM}.xml"])
        atomic_write(target, text)
    return ModelPaths(model, root, aircraft_dir, root / "engine", root / "systems")


def overlay_xml(stock_xml: bytes, stock_dir: Path, overlay_dir: Path, systems: list[Path]) -> bytes:
    """The stock aircraft XML with `systems` appended, top-level `<output>`s and `<input>`s removed and
    stock file references made relative to `overlay_dir` (JSBSim resolves them against the aircraft folder)."""
    root = ET.fromstring(stock_xml)
    for io in (*root.findall("output"), *root.findall("input")):
        root.remove(io)
    for el in root:
        name = el.get("file")
        if el.tag in _FILE_ELEMENTS and name and (stock_dir / f"{name}.xml").is_file():
            el.set("file", _relative(stock_dir / name, overlay_dir))
    # Systems run in document order: ours go just before <flight_control> so the FCS reads the autopilot's
    # surface commands in the same frame.
    insert_at = next((i for i, el in enumerate(root) if el.tag == "flight_control"), len(root))
    for offset, path in enumerate(systems):
        el = ET.Element("system", {"file": _relative(path.with_suffix(""), overlay_dir)})
        el.tail = "\n"
        root.insert(insert_at + offset, el)
    return b'<?xml version="1.0"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _relative(path: Path, start: Path) -> str:
    # JSBSim joins the attribute onto the aircraft folder, so an absolute path would not work.
    return Path(os.path.relpath(path, start)).as_posix()
