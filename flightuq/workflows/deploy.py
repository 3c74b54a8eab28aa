"""Deploy a trained run behind the uncertainty monitor: the same starts flown with and without it.

Writes into the run folder (default RUN/deploy/<scenario>-<hash>-<backend>-seed<seed>-<contingency>-<channel>-
<normalise>-t<threshold>-r<release>-d<dwell>, `default_folder_name`; <hash> is the resolved scenario's, so an
edited copy under the same name gets its own folder): deploy.json, deploy.md,
deploy.rrd (both flights, tracks coloured by controller, the controller lane, the normalised series against
the threshold, the fields) and figure2.png (the paper's Figure 2). RUN/normalisation.json is computed
beside the model on first use. Every option, and that every output folder can be written, is checked
before anything is loaded or written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from flightuq.arguments import not_a_folder, unwritable
from flightuq.deployment.contingencies import check_contingency
from flightuq.deployment.monitor import DEFAULT_THRESHOLD, check_channel, check_thresholds
from flightuq.deployment.normalisation import Normaliser, check_method
from flightuq.deployment.normalisation_file import scenario_key
from flightuq.episodes.episode import Episode
from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.run_files import BUFFER_FILE, MODEL_FILE, NORMALISATION_FILE
from flightuq.scenario import Scenario
from flightuq.workflows.common import (
    check_backend,
    check_episodes,
    check_out_folder,
    open_recorder,
    run_folder,
    run_scenario,
    viewer_hint,
)
from flightuq.workflows.options import DeployOptions

FIGURE_FILE = "figure2.png"
CONSOLE_SWITCHES = 3  # switches printed per episode (the files keep every one)
FIELD_HEADINGS = 8  # headings of the min-max field, as descend-uncertainty averages


@dataclass
class Deployment:
    """What a deploy run produced."""

    folder: Path
    policy_only: list[Episode]
    monitored: list[Episode]
    report: dict[str, Any]
    recording: Path | None
    figure: Path


def check_options(options: DeployOptions) -> tuple[float, float]:
    """Every option that needs no file; returns (engage, release)."""
    options.recording.check()
    check_episodes(options.episodes)
    check_backend(options.backend)
    check_channel(options.channel)
    check_method(options.normalise)
    check_contingency(options.contingency)
    if options.false_alarm_rate is not None:
        return _check_calibrated(options)
    threshold = DEFAULT_THRESHOLD[options.normalise] if options.threshold is None else options.threshold
    return check_thresholds(options.normalise, threshold, options.release, options.dwell)


def _check_calibrated(options: DeployOptions) -> tuple[float, float]:
    """--false-alarm-rate's checks; the thresholds come from the calibration flights (NaN until then)."""
    from flightuq.deployment.calibration import check_disjoint
    from flightuq.deployment.normalisation import check_alpha

    check_alpha(options.false_alarm_rate)
    if options.threshold is not None:
        raise ConfigError(
            f"--threshold {options.threshold:g}: --false-alarm-rate sets the threshold; give one of the two"
        )
    check_thresholds(options.normalise, 1.0, None, options.dwell)  # the dwell
    check_disjoint(options.seed, options.episodes)
    return math.nan, math.nan


def default_folder_name(scenario: Scenario, options: DeployOptions, engage: float, release: float) -> str:
    """Every setting that changes the flights is in the name, so that comparing contingencies (or channels,
    scales, thresholds, or two versions of a scenario file) keeps each one's results instead of overwriting
    the last. The scenario is `<name>-<hash of the resolved scenario>` (`scenario_key`)."""
    return (
        f"{scenario_key(scenario)}-{options.backend}-seed{options.seed}-{options.contingency}-{options.channel}-"
        f"{options.normalise}-t{engage:g}-r{release:g}-d{options.dwell}"
    )


def check_writable(options: DeployOptions) -> None:
    """The output folder, and the run folder where RUN/normalisation.json is still to be written, can be
    written: checked before the run is loaded, so that a refusal leaves both as they were."""
    check_out_folder(options.out or Path(options.run) / "deploy", "--out" if options.out else "RUN")
    if not (Path(options.run) / NORMALISATION_FILE).is_file() and (problem := unwritable(options.run)):
        raise ConfigError(f"RUN {options.run}: {problem} (deploy writes {NORMALISATION_FILE} there)")


def check_run(run: Path, needed_by: str = "deploy") -> tuple[Path, Path]:
    """The run's final model and its replay buffer; `needed_by` is what the user asked for that needs them."""
    run = Path(run)
    if not run.is_dir():
        raise ConfigError(f"RUN {run}: {not_a_folder(run)}")
    for name in (MODEL_FILE, BUFFER_FILE):
        if not (run / name).is_file():
            if needed_by != "deploy":  # e.g. field --normalise z: name the option the user typed
                raise ConfigError(
                    f"{needed_by}: RUN {run} has no {name} (it needs a finished run's model and the replay "
                    "buffer saved with it)"
                )
            raise ConfigError(
                f"RUN {run}: no {name} (deploy needs a finished run's model and the replay buffer saved with it)"
            )
    return run / MODEL_FILE, run / BUFFER_FILE


@dataclass
class Setup:
    """A run loaded for deployment: the agent's policy alone and behind the monitor, and what scores it."""

    agent: Any
    scenario: Scenario
    source: Any  # flightuq.deployment.sources.AgentSource
    normaliser: Normaliser
    norm_file: Any  # flightuq.deployment.normalisation_file.NormalisationFile
    field: Any  # the heading-averaged field over the scenario's grid
    policy: Any  # AgentController
    monitored: Any  # SwitchingController
    engage: float = math.nan
    release: float = math.nan
    calibration: dict[str, Any] | None = None  # --false-alarm-rate: the threshold and its flights


def prepare(options: DeployOptions, engage: float, release: float, say: Callable[[str], None]) -> Setup:
    """Load the run and its scenario (both checked), normalise (RUN/normalisation.json), build the monitor."""
    model, buffer = check_run(options.run)
    from flightuq.agent.train import configure_runtime
    from flightuq.agent.trained import load_agent

    configure_runtime(1)  # one torch thread: a decision scores one row, and threads only contend (as train)
    agent = load_agent(options.run)
    if not agent.config.env_id.startswith("flightuq/"):
        raise ConfigError(f"RUN {options.run}: trained on {agent.config.env_id}, not a flightuq task")
    scenario = run_scenario(agent, options.scenario)
    check_contingency(options.contingency, scenario)

    from flightuq.controllers.agent import AgentController
    from flightuq.deployment.monitored import monitored_controller
    from flightuq.deployment.normalisation_file import NormalisationFile, heading_averaged_field
    from flightuq.deployment.sources import AgentSource

    source = AgentSource(agent)
    norm_file = NormalisationFile(options.run, model, buffer)
    field_ = heading_averaged_field(source, scenario, FIELD_HEADINGS)
    norm_file.ensure(source, agent.buffer_observations, step=agent.step, scenario=scenario, field=field_)
    for note in norm_file.notes:
        say(note)
    normaliser = norm_file.normaliser(options.normalise, scenario)
    policy = AgentController(agent)
    calibration = None
    if options.false_alarm_rate is not None:
        told = len(norm_file.notes)
        engage, release, calibration = _calibrate(
            options, agent, scenario, policy, source, norm_file, normaliser
        )
        for note in norm_file.notes[told:]:
            say(note)
    monitored = monitored_controller(
        scenario,
        source,
        normaliser,
        policy=policy,
        channel=options.channel,
        engage=engage,
        release=release,
        dwell=options.dwell,
        contingency=options.contingency,
        on_switch=options.on_switch,
    )
    return Setup(
        agent,
        scenario,
        source,
        normaliser,
        norm_file,
        field_,
        policy,
        monitored,
        engage,
        release,
        calibration,
    )


def _calibrate(
    options: DeployOptions,
    agent: Any,
    scenario: Scenario,
    policy: Any,
    source: Any,
    norm_file: Any,
    normaliser: Normaliser,
) -> tuple[float, float, dict[str, Any]]:
    """(engage, release, record) of --false-alarm-rate: the conformal threshold on the held-out flights of
    the policy on its own scenario and backend (flown once, kept in RUN/normalisation.json)."""
    from flightuq.deployment.calibration import calibrated_threshold, fly_calibration, release_for
    from flightuq.deployment.normalisation_file import scenario_key

    own = run_scenario(agent, None)
    env_id = agent.config.env_id
    flights = norm_file.calibration(
        f"{scenario_key(own)}/{env_id}", lambda: fly_calibration(env_id, own, policy, source)
    )
    # A min-max scale spans the deployed scenario's field: its thresholds are kept per scenario.
    scale = f"minmax:{scenario_key(scenario)}" if options.normalise == "minmax" else options.normalise
    entry = calibrated_threshold(flights, normaliser, options.channel, options.false_alarm_rate, scale)
    norm_file.save()
    release = release_for(options.normalise, entry["threshold"], options.release)
    record = {
        **entry,
        "release": release,
        "flights": {k: flights[k] for k in ("scenario", "backend", "seeds", "flights", "decisions")},
    }
    return entry["threshold"], release, record


def fly_both(setup: Setup, options: DeployOptions, folder: Path) -> tuple[list[Episode], list[Episode]]:
    """Each start flown by the policy alone, then monitored; both recorded as they end."""
    from flightuq.episodes.loop import fly_episode

    recorder = open_recorder(
        "flight", options.recording, folder, "deploy.rrd", label="deploy", scenario=setup.scenario
    )
    env = gym.make(check_backend(options.backend), scenario=setup.scenario)
    bare, monitored = [], []
    try:
        if recorder is not None:
            for name in ("u_e", "u_a"):
                recorder.log_field(name, setup.field.lat_deg, setup.field.lon_deg, getattr(setup.field, name))
        for k in range(options.episodes):
            seed = options.seed + k
            bare.append(fly_episode(env, setup.policy, index=k, seed=seed))
            monitored.append(fly_episode(env, setup.monitored, index=k, seed=seed))
            if recorder is not None:
                recorder.log_episode(k, bare[-1], label="policy-only")
                recorder.log_episode(k, monitored[-1], label="monitored")
    finally:
        env.close()
        if recorder is not None:
            recorder.close()
    return bare, monitored


def deploy(options: DeployOptions, say: Callable[[str], None] = print) -> Deployment:
    """Fly options.episodes starts (seeds seed, seed + 1, ...) with the policy alone and monitored; print
    the tables and the switches, write the files of the module docstring."""
    from flightuq.deployment.figure import plot_deployment
    from flightuq.deployment.report import deployment_report, markdown_report

    engage, release = check_options(options)
    check_run(options.run)
    check_writable(options)
    setup = prepare(options, engage, release, say)
    engage, release = setup.engage, setup.release  # --false-alarm-rate: the calibrated ones
    scenario = setup.scenario
    folder = options.out or Path(options.run) / "deploy" / default_folder_name(
        scenario, options, engage, release
    )
    run_folder(folder, "deploy")
    bare, monitored = fly_both(setup, options, folder)
    monitor = {
        "channel": options.channel,
        "normalise": options.normalise,
        "threshold": engage,
        "release": release,
        "dwell": options.dwell,
        "contingency": options.contingency,
    }
    header = {
        "run": str(options.run),
        "step": setup.agent.step,
        "scenario": scenario.name,
        # Which scenario exactly: its file's name can stay while its content changes.
        "scenario_key": scenario_key(scenario),
        "scenario_source": scenario.source,
        "scenario_resolved": scenario.to_dict(),
        "backend": options.backend,
        "seed": options.seed,
        "monitor": monitor,
        "normalisation": {"file": str(setup.norm_file.path), **setup.normaliser.describe()},
    }
    if setup.calibration is not None:
        header["calibration"] = setup.calibration
    report = deployment_report(bare, monitored, header)
    figure = plot_deployment(
        setup.source, setup.normaliser, options.channel, scenario, monitored, folder / FIGURE_FILE, engage
    )
    report["figure"] = str(figure)
    text = _calibration_line(setup.calibration) + markdown_report(report)
    atomic_write(folder / "deploy.json", json.dumps(report, indent=2) + "\n")
    atomic_write(folder / "deploy.md", text)
    say(
        f"{scenario.name} on {options.backend}: monitor on {options.channel} ({options.normalise}, threshold "
        f"{engage:g}, release {release:g}, dwell {options.dwell}), contingency {options.contingency}\n"
    )
    say(_calibration_line(setup.calibration) + markdown_report(report, switches_per_episode=CONSOLE_SWITCHES))
    recording = folder / "deploy.rrd" if options.recording.record else None
    say(f"run folder: {folder}" + (f"  (open the recording: {viewer_hint(recording)})" if recording else ""))
    return Deployment(folder, bare, monitored, report, recording, figure)


def _calibration_line(calibration: dict[str, Any] | None) -> str:
    """What --false-alarm-rate chose, and the false-alarm rate it achieves on its own flights."""
    if calibration is None:
        return ""
    c, f = calibration, calibration["flights"]
    return (
        f"Threshold {c['threshold']:.4g} ({c['normalise']}, {c['channel']}): the split-conformal "
        f"{1 - c['alpha']:g} quantile of {c['decisions']} decisions of {f['flights']} held-out flights of the "
        f"policy alone on {f['scenario']} ({f['backend']}, seeds {f['seeds'][0]}-{f['seeds'][1]}); it "
        f"alarms on {c['achieved_false_alarm_rate']:.2%} of them (target <= {c['alpha']:.2%}).\n\n"
    )
