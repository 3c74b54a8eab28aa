"""`RUN/normalisation.json`: the normalisation statistics, computed once, saved beside the model.

From the replay buffer at (s, pi(s)) (the deterministic policy's action, not the stored exploratory one):
each channel's mean and std (z) and Gamma MLE (gamma). Per scenario: the min and max of the heading-averaged
field over that scenario's grid (minmax; a scenario is keyed by a hash of its resolved contents, so an edited
scenario gets a new entry). The file records the size, mtime and SHA-256 of the model and buffer it was
computed from; when either hash differs (a resumed or retrained run), or the file is missing, unreadable or
of another format, everything is recomputed. Under "calibration", per scenario and backend, the held-out
flights of `flightuq deploy --false-alarm-rate` (`calibration`) with the thresholds taken from them. Written
atomically.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.channels import CHANNELS, RAW_NAME
from flightuq.deployment.normalisation import Normaliser, buffer_stats, field_range, robust_field_range
from flightuq.episodes.fields import UncertaintyField, policy_field, scenario_grid
from flightuq.fileio import atomic_write
from flightuq.run_files import NORMALISATION_FILE
from flightuq.scenario import Scenario

FORMAT = 1


def fingerprint(path: Path) -> dict[str, Any]:
    """What identifies a file's contents: name, size, mtime and SHA-256."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    stat = path.stat()
    return {
        "file": path.name,
        "size": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "sha256": digest.hexdigest(),
    }


def scenario_key(scenario: Scenario) -> str:
    """`<name>-<12 hex>`: the name for people, the hash of the resolved scenario for staleness."""
    text = json.dumps(scenario.to_dict(), sort_keys=True)
    return f"{scenario.name}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def heading_averaged_field(
    source: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], scenario: Scenario, headings: int = 8
) -> UncertaintyField:
    """The source's (u_e, u_a) at (s, pi(s)) over `scenario_grid`, averaged over `headings` headings (the
    paper's Figure 2 background and the min-max scale)."""
    return policy_field(source, scenario, *scenario_grid(scenario), headings=headings)


class NormalisationFile:
    """The file of the module docstring for one run's model and buffer."""

    def __init__(self, run_dir: Path, model: Path, buffer: Path) -> None:
        self.path = Path(run_dir) / NORMALISATION_FILE
        self.sources = {"model": fingerprint(model), "buffer": fingerprint(buffer)}
        self.notes: list[str] = []  # what was (re)computed and why, for the run's output
        self.doc = self._read()

    def _read(self) -> dict[str, Any] | None:
        if not self.path.is_file():
            self.notes.append(f"{self.path.name}: missing, computing it")
            return None
        try:
            doc = json.loads(self.path.read_text())
            fresh = doc["format"] == FORMAT and all(
                doc["computed_from"][k]["sha256"] == v["sha256"] for k, v in self.sources.items()
            )
        except (OSError, ValueError, KeyError, TypeError):
            self.notes.append(f"{self.path.name}: unreadable, recomputing it")
            return None
        if not fresh:
            self.notes.append(f"{self.path.name}: stale (model or buffer changed since), recomputing it")
            return None
        return doc

    def ensure(
        self,
        source: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
        observations: Callable[[], np.ndarray],
        *,
        step: int | None = None,
        scenario: Scenario | None = None,
        field: UncertaintyField | None = None,
    ) -> dict[str, Any]:
        """The document, with buffer statistics and (given `scenario` and its `field`) that scenario's
        min-max entry; computes what is missing and writes the file when anything changed."""
        changed = False
        if self.doc is None:
            obs = observations()
            u_e, u_a = source(obs)
            self.doc = {
                "format": FORMAT,
                "computed_from": {
                    **self.sources,
                    "rows": len(obs),
                    "step": step,
                    "actions": "deterministic policy action pi(s), not the buffer's exploratory actions",
                },
                "epistemic": buffer_stats(u_e),
                "aleatoric": buffer_stats(u_a),
                "minmax": {},
            }
            changed = True
        # "robust" missing: an entry written before robust-minmax existed; computed again with it.
        entry = self.doc["minmax"].get(scenario_key(scenario)) if scenario is not None else None
        if scenario is not None and field is not None and (entry is None or "robust" not in entry):
            self.doc["minmax"][scenario_key(scenario)] = {
                "scenario": scenario.name,
                "grid": {
                    "lat_deg": [float(field.lat_deg[0]), float(field.lat_deg[-1]), len(field.lat_deg)],
                    "lon_deg": [float(field.lon_deg[0]), float(field.lon_deg[-1]), len(field.lon_deg)],
                    "headings": len(field.headings_deg),
                },
                **{c: field_range(getattr(field, RAW_NAME[c])) for c in CHANNELS},
                "robust": {c: robust_field_range(getattr(field, RAW_NAME[c])) for c in CHANNELS},
            }
            self.notes.append(f"{self.path.name}: min-max over the {scenario.name} field added")
            changed = True
        if changed:
            atomic_write(self.path, json.dumps(self.doc, indent=2) + "\n")
        return self.doc

    def calibration(self, key: str, fly: Callable[[], dict[str, Any]]) -> dict[str, Any]:
        """The held-out calibration flights stored under `key` (`deployment.calibration`), flown by `fly()`
        and written when missing; `save()` after adding a threshold to them."""
        assert self.doc is not None, "call ensure() first"
        stored = self.doc.setdefault("calibration", {})
        if key not in stored:
            stored[key] = fly()
            self.notes.append(f"{self.path.name}: calibration flights ({stored[key]['flights']}) added")
            self.save()
        return stored[key]

    def save(self) -> None:
        assert self.doc is not None
        atomic_write(self.path, json.dumps(self.doc, indent=2) + "\n")

    def normaliser(self, method: str, scenario: Scenario | None = None) -> Normaliser:
        """The normaliser for `method` (minmax: the entry of `scenario`, which `ensure` must have added)."""
        assert self.doc is not None, "call ensure() first"
        doc = self.doc
        if method in ("minmax", "robust-minmax"):
            if scenario is None:
                raise ValueError(f"{method}: needs the scenario whose field it was computed over")
            doc = self.doc["minmax"][scenario_key(scenario)]
            doc = doc["robust"] if method == "robust-minmax" else doc
        return Normaliser.from_params(method, doc["epistemic"], doc["aleatoric"])
