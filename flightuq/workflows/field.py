"""`flightuq field`: a run's heading-averaged uncertainty field on a grid, as .npz, PNG and a recording.

Everything the user gave is checked (and the run loaded) before the output folder is made, so bad input
writes nothing. The network part is the run's `agent.inference.PolicyInference` (torch, in the run's matmul
precision).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.arguments import MAX_GRID_POINTS, not_a_folder, unwritable
from flightuq.callables import PolicyUncertainty
from flightuq.channels import CHANNELS, WATCHED
from flightuq.episodes.fields import (
    UncertaintyField,
    minmax,
    policy_field,
    save_field,
    scenario_grid,
)
from flightuq.errors import ConfigError
from flightuq.run_files import NORMALISATION_FILE
from flightuq.scenario import Scenario
from flightuq.workflows.common import check_out_folder, open_recorder, run_folder, run_scenario, viewer_hint
from flightuq.workflows.options import FIELD_NORMALISATIONS, FieldOptions

MAX_HEADINGS = 360
FILE_STEM = "field"


@dataclass
class FieldOutputs:
    """What `field_command` computed and wrote (`recording` None with record off)."""

    folder: Path
    field: UncertaintyField
    normalised: np.ndarray | None
    metadata: dict[str, Any]
    npz: Path
    png: Path
    recording: Path | None = None


def check_field_options(options: FieldOptions) -> None:
    """ConfigError naming the option and what is allowed, for anything out of range."""
    if options.channel not in WATCHED:
        raise ConfigError(f"--channel {options.channel}: must be one of {', '.join(WATCHED)}")
    if options.normalise not in FIELD_NORMALISATIONS:
        raise ConfigError(
            f"--normalise {options.normalise}: must be one of {', '.join(FIELD_NORMALISATIONS)}"
        )
    n_lat, n_lon = options.grid
    if not all(2 <= n <= MAX_GRID_POINTS for n in (n_lat, n_lon)):
        raise ConfigError(
            f"--grid {n_lat}x{n_lon}: each of NLATxNLON must be an integer in 2..{MAX_GRID_POINTS}"
        )
    if not 1 <= options.headings <= MAX_HEADINGS:
        raise ConfigError(f"--headings {options.headings}: must be an integer in 1..{MAX_HEADINGS}")
    if options.bounds is not None:
        lat0, lat1, lon0, lon1 = options.bounds
        if not (-90.0 <= lat0 < lat1 <= 90.0 and -180.0 <= lon0 < lon1 <= 180.0):
            raise ConfigError(
                f"--bounds {lat0:g},{lat1:g},{lon0:g},{lon1:g}: LAT0,LAT1,LON0,LON1 with "
                "-90 <= LAT0 < LAT1 <= 90 and -180 <= LON0 < LON1 <= 180"
            )


def load_run(run: Path) -> Any:
    """The run's `TrainedAgent`; ConfigError naming RUN when the folder is missing or holds no model."""
    if not Path(run).is_dir():
        raise ConfigError(f"RUN {run}: {not_a_folder(Path(run))} (a `flightuq train` output folder)")
    from flightuq.agent import load_agent  # torch only once the arguments are known good

    try:
        return load_agent(run)
    except ConfigError as e:
        raise ConfigError(f"RUN {e}") from None


def field_grid(scenario: Scenario, options: FieldOptions) -> tuple[np.ndarray, np.ndarray]:
    n_lat, n_lon = options.grid
    if options.bounds is None:
        return scenario_grid(scenario, n_lat, n_lon)
    lat0, lat1, lon0, lon1 = options.bounds
    return np.linspace(lat0, lat1, n_lat), np.linspace(lon0, lon1, n_lon)


Scorer = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def check_calibration(options: FieldOptions) -> None:
    """For z and gamma: the run's model and replay buffer must be there (the statistics come from the
    buffer, through `flightuq.deployment`); checked before anything is loaded or written."""
    if options.normalise in ("z", "gamma"):
        from flightuq.workflows.deploy import check_run

        check_run(options.run, needed_by=f"--normalise {options.normalise}")


def check_outputs(options: FieldOptions) -> None:
    """The output folder, and for z and gamma the run folder (RUN/normalisation.json, if still to be
    written), can be written; the recording options are good: checked before any work."""
    options.recording.check()
    if options.out is not None:
        check_out_folder(options.out)
    else:
        check_out_folder(Path("runs"), "the default output folder")  # runs/field-<time> goes there
    norm_file = Path(options.run) / NORMALISATION_FILE
    if (
        options.normalise in ("z", "gamma")
        and not norm_file.is_file()
        and (problem := unwritable(options.run))
    ):
        raise ConfigError(
            f"--normalise {options.normalise}: RUN {options.run}: {problem} ({norm_file.name} goes there)"
        )


def normaliser_for(
    agent: Any, options: FieldOptions, say: Callable[[str], None] = print
) -> tuple[Scorer | None, dict[str, Any] | None]:
    """((u_e, u_a) -> (s_e, s_a), its parameters) for `options.normalise`; (None, None) for "none".
    minmax is over the field itself; z and gamma use the run's buffer statistics at (s, pi(s)) from
    `RUN/normalisation.json` (computed and saved there on first use, as `flightuq deploy` does)."""
    method = options.normalise
    if method == "none":
        return None, None
    if method == "minmax":
        return (lambda u_e, u_a: (minmax(u_e), minmax(u_a))), {"method": "minmax", "over": "this field"}
    if method == "robust-minmax":
        from flightuq.deployment.normalisation import ROBUST_QUANTILES, robust_minmax

        meta = {"method": method, "over": "this field", "quantiles": list(ROBUST_QUANTILES)}
        return (lambda u_e, u_a: (robust_minmax(u_e), robust_minmax(u_a))), meta
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.sources import AgentSource
    from flightuq.workflows.deploy import check_run

    model, buffer = check_run(options.run)
    norm_file = NormalisationFile(options.run, model, buffer)
    norm_file.ensure(AgentSource(agent), agent.buffer_observations, step=agent.step)
    for note in norm_file.notes:
        say(note)
    normaliser = norm_file.normaliser(method)
    return normaliser.score, normaliser.describe()


def agent_source(agent: Any) -> tuple[PolicyUncertainty, str]:
    """(obs -> (u_e, u_a) at (s, pi(s)), the inference backend's name) for a loaded `TrainedAgent`."""
    return agent.uncertainty_at, agent.inference.name


def field_command(options: FieldOptions, say: Callable[[str], None] = print) -> FieldOutputs:
    """Check the options, load the run, compute the field, write `field.npz`, `field.png` and (with
    `record`) `field.rrd` into the output folder, and print where and the field's min/median/max."""
    check_field_options(options)
    check_calibration(options)
    check_outputs(options)
    agent = load_run(options.run)
    scenario = run_scenario(agent, options.scenario)
    lat, lon = field_grid(scenario, options)
    source, evaluator = agent_source(agent)
    from flightuq.agent.train import configure_runtime

    configure_runtime(max(1, int(agent.config.agent.torch_threads)))  # the run's threads (default 1)
    started = time.perf_counter()
    raw = policy_field(source, scenario, lat, lon, options.headings)
    wall_s = time.perf_counter() - started
    scorer, scale_params = normaliser_for(agent, options, say)
    scored = None if scorer is None else raw.scored(scorer)
    normalised = None if scored is None else scored.channel(options.channel)

    folder = run_folder(options.out, "field")
    metadata = {
        "run": str(options.run),
        "model": str(agent.source),
        "model_step": int(agent.step),
        "scenario": scenario.name,
        "channel": options.channel,
        "grid": [len(lat), len(lon)],
        "headings": options.headings,
        "normalise": options.normalise,
        "normaliser": scale_params,
        "bounds": [float(lat[0]), float(lat[-1]), float(lon[0]), float(lon[-1])],
        "wall_time_s": round(wall_s, 3),
        "states": len(lat) * len(lon) * options.headings,
        "evaluator": evaluator,
        "matmul_precision": agent.config.agent.matmul_precision,
    }
    extra = {} if normalised is None else {"normalised": normalised}
    npz = save_field(folder / f"{FILE_STEM}.npz", raw, metadata, **extra)
    title = f"{Path(options.run).name} at step {agent.step}: {options.channel}, mean of {options.headings} headings"
    from flightuq.figures import plot_field  # matplotlib: ~0.4 s, not for a bad option

    png = plot_field(
        raw if scored is None else scored,
        scenario,
        channel=options.channel,
        out=folder / f"{FILE_STEM}.png",
        title=title,
        scale=None if scorer is None else options.normalise,
    )
    recording = record_field(folder, scenario, raw, normalised, options)

    say(
        f"field of {options.run} (model step {agent.step}): {len(lat)} x {len(lon)} cells x "
        f"{options.headings} headings = {metadata['states']:,} states in {wall_s:.2f} s ({evaluator})"
    )
    for name, values in _summaries(raw, normalised, options):
        say(f"  {name:<24s} " + "  ".join(f"{k} {v:.4g}" for k, v in _spread(values).items()))
    say(
        f"wrote {npz} ({', '.join(['lat_deg', 'lon_deg', 'headings_deg', 'u_e', 'u_a', *extra, 'metadata'])})"
    )
    say(f"wrote {png}")
    if recording is not None:
        say(f"wrote {recording} (open it: {viewer_hint(recording)})")
    return FieldOutputs(folder, raw, normalised, metadata, npz, png, recording)


def record_field(
    folder: Path,
    scenario: Scenario,
    field_: UncertaintyField,
    normalised: np.ndarray | None,
    options: FieldOptions,
) -> Path | None:
    """u_e, u_a and (when asked) the normalised map as fields of `field.rrd` (and/or a live viewer, as
    `options.recording` says); the file's path, or None when none was written."""
    recorder = open_recorder(
        "flight", options.recording, folder, f"{FILE_STEM}.rrd", label="field", scenario=scenario
    )
    if recorder is None:
        return None
    try:
        recorder.log_field("u_e", field_.lat_deg, field_.lon_deg, field_.u_e)
        recorder.log_field("u_a", field_.lat_deg, field_.lon_deg, field_.u_a)
        if normalised is not None:
            name = f"{options.channel}_{options.normalise}"
            recorder.log_field(name, field_.lat_deg, field_.lon_deg, normalised)
    finally:
        recorder.close()
    return folder / f"{FILE_STEM}.rrd" if options.recording.record else None


def _summaries(
    raw: UncertaintyField, normalised: np.ndarray | None, options: FieldOptions
) -> list[tuple[str, np.ndarray]]:
    rows = [(f"u_e ({CHANNELS[0]})", raw.u_e), (f"u_a ({CHANNELS[1]})", raw.u_a)]
    if options.channel != "both":
        rows = [rows[CHANNELS.index(options.channel)]]
    if normalised is not None:
        rows.append((f"{options.channel} {options.normalise}", normalised))
    return rows


def _spread(values: np.ndarray) -> dict[str, float]:
    return {
        "min": float(np.nanmin(values)),
        "median": float(np.nanmedian(values)),
        "max": float(np.nanmax(values)),
    }
