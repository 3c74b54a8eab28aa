"""Every workflow's options dataclass, each field declared once with its command-line option.

A field made with `option(default, help, ...)` is one flag of its command: `flightuq.commands.options`
builds the parser from these fields (`add_options`) and the dataclass back from the parsed arguments
(`options_from`), so a default, its help text and its argument type are written here only. Help text may
name the default as `{default}`; a help given as a function is called when the parser is built (its
choices live in modules too heavy for start-up). Fields without a help (`on_switch`, the demo's deployment
details) are for the Python API; a `recording` field becomes `--record/--no-record`, `--rerun-connect` and
`--rerun-spawn`.

This module imports no workflow, so building a parser stays light (tests/test_cli_inputs.py); the workflows
import their options from here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightuq.arguments import (
    COUNT,
    IN_FILE,
    IN_FOLDER,
    NON_NEGATIVE,
    OUT_FILE,
    OUT_FOLDER,
    RUN_FOLDER,
    SEED,
    Integer,
    Number,
    grid_shape,
)
from flightuq.channels import WATCHED
from flightuq.registration import BACKENDS
from flightuq.scenario import DEFAULT_SCENARIO
from flightuq.workflows.common import RecordingOptions

if TYPE_CHECKING:
    from flightuq.episodes.episode import SwitchEvent

RUNS_ON = ("local", "ray")  # `--runs-on`: where sweep, reproduce and explore train their runs (pool or Ray)
STUDY_SCALES = (
    "quick",
    "paper",
    "paper-1m",
)  # `flightuq reproduce --scale`: the shipped studies/<scale>.toml
# `flightuq deploy`'s default contingency, also the demo's. The baseline flies to the goal around the detector;
# the paper's descend-uncertainty (and confident-action, which falls back to it) turns back at the goal line,
# where u_e rises (no data lies past it). On a demo-sized agent (10 k steps) on paper-north, 3 episodes,
# seed 0: baseline 3 of 3 monitored flights reached the goal (1-3 switches each), descend-uncertainty 0 of 3
# (all truncated, 3-5 switches), confident-action 0 of 3; alone 3 of 3 (docs/deployment.md).
DEPLOY_CONTINGENCY = "baseline"
EXPLORE_SCALES = {"quick": "exploration-quick", "full": "exploration"}  # `flightuq explore --scale` -> study
FIELD_NORMALISATIONS = ("none", "minmax", "robust-minmax", "z", "gamma")  # `flightuq field --normalise`


def option(
    default: Any = dataclasses.MISSING,
    help: str | Callable[[], str] = "",
    *,
    factory: Callable[[], Any] | None = None,
    flag: str | None = None,
    metavar: str | None = None,
    type: Callable[[str], Any] | None = None,
    choices: Any = None,
    action: str | type | None = None,
    parse: Callable[[str], Any] | None = None,
    shown: Callable[[Any], str] | None = None,
    was: tuple[str, str] | None = None,
) -> Any:
    """A field and its option: `flag` (default `--` + the name with dashes; a required field is a positional
    argument named `metavar`), the argument `type` (from `flightuq.arguments`), argparse `choices` or
    `action`, and `parse`: text given on the command line -> the field's value (its errors are the
    workflow's one-line `ConfigError`s). `shown` writes the default where the help says `{default}`; `was`
    = (old flag, why): the option's former spelling, refused in one line that names the new one."""
    metadata = {
        "help": help,
        "flag": flag,
        "metavar": metavar,
        "type": type,
        "choices": choices,
        "action": action,
        "parse": parse,
        "shown": shown,
        "was": was,
    }
    if factory is not None:
        return field(default_factory=factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def recording() -> Any:
    return field(default_factory=RecordingOptions, metadata={"recording": True})


def _scenario(help: str = "bundled name or .toml path (default: paper)") -> Any:
    return option(DEFAULT_SCENARIO, help)


def _run_scenario(help: str = "scenario to fly (default: the run's own)") -> Any:
    return option(None, help)


def _backend() -> Any:
    return option("kinematic", "dynamics (default: {default})", choices=sorted(BACKENDS))


def _controller(default: str = "baseline") -> Any:
    return option(
        default,
        "'baseline', 'hold-heading', a training run folder or a checkpoint (.safetensors) in one (default: "
        "{default})",
    )


def _flown_scenario() -> Any:
    # None: the run's own for a run's controller (as evaluate and deploy), else DEFAULT_SCENARIO.
    return option(
        None, f"bundled name or .toml path (default: a run's own scenario; {DEFAULT_SCENARIO} for a built-in)"
    )


def _episodes(default: int, help: str = "episodes to fly (default: {default})") -> Any:
    return option(default, help, type=COUNT)


# One seed convention on every command that flies: episode k (sub-env k of an evaluation) is reset with
# --seed + k, default 0, so the same seed gives the same starts on fly, evaluate, compare, deploy and demo.
EPISODE_SEEDS = "episode k is reset with seed + k"


def _seed(default: int = 0, what: str = EPISODE_SEEDS) -> Any:
    return option(default, f"{what}, >= 0 (default: {{default}})", type=SEED)


def _out(command: str) -> Any:
    return option(None, f"run folder (default: runs/{command}-<time>)", type=OUT_FOLDER)


def _run(help: str = "run folder written by `flightuq train`") -> Any:
    return option(help=help, metavar="RUN", type=RUN_FOLDER)


def _progress() -> Any:
    return option(True, "no progress bar", flag="--no-progress", action="store_false")


# --runs-on, --workers, --address, --cpus-per-run: where sweep, reproduce and explore train their runs.
def _runs_on() -> Any:
    return option(
        "local",
        "where the runs train: a local process pool or Ray (default: {default})",
        choices=RUNS_ON,
        was=(
            "--backend",
            "--runs-on local|ray says where the runs train, the config's backend key the dynamics",
        ),
    )


def _workers() -> Any:
    return option(None, "runs at a time locally (default: this machine's cores)", type=COUNT)


def _address() -> Any:
    return option(None, "Ray: address of an existing cluster (default: a local instance)")


def _cpus_per_run() -> Any:
    return option(1.0, "Ray: CPUs each run reserves (default: {default})", type=Number(0.0, strict=True))


@dataclass
class FlyOptions:
    scenario: str | None = _flown_scenario()
    backend: str = _backend()
    controller: str = _controller()
    episodes: int = _episodes(5)
    seed: int = _seed()
    out: Path | None = _out("fly")
    recording: RecordingOptions = recording()


@dataclass
class CompareOptions:
    scenario: str | None = _flown_scenario()
    controller: str = _controller()
    episodes: int = _episodes(5)
    seed: int = _seed()
    out: Path | None = _out("compare")
    recording: RecordingOptions = recording()


@dataclass
class EvaluateOptions:
    run: Path = _run()
    episodes: int = _episodes(100)
    backend: str = _backend()
    scenario: str | None = _run_scenario()  # None: the run's own
    seed: int = _seed()
    out: Path | None = option(None, "also write the JSON to this file", type=OUT_FILE)
    recording: RecordingOptions = recording()
    record_episodes: int = option(
        5,
        "episodes to record (the first ones, same starts as the evaluation; default {default}), into "
        "RUN/evaluate/<backend>-seed<seed>/episodes.rrd",
        type=NON_NEGATIVE,
    )


@dataclass
class DemoOptions:
    scenario: str = _scenario()
    controller: str = _controller("train")
    episodes: int = _episodes(3)
    seed: int = _seed()
    out: Path | None = _out("demo")
    recording: RecordingOptions = recording()
    steps: int = option(40_000, "training steps (default: {default})", type=Integer(1))
    lambda_e: float = option(1e-3, "initial epistemic bonus weight (default: {default})", type=Number(0.0))
    eval_episodes: int = option(100, "evaluation episodes (default: {default})", type=COUNT)
    jsbsim: bool = option(
        True,
        "also fly one recorded episode on JSBSim (default: {default})",
        action="boolean",
    )
    # `--deploy/--no-deploy` (the command's) chooses between this and None: no deployment step.
    deploy_scenario: str | None = "paper-north"
    deploy_episodes: int = 3
    deploy_contingency: str = DEPLOY_CONTINGENCY  # as `flightuq deploy`'s default


def _deploy_help(name: str) -> Callable[[], str]:
    """Help naming choices that live in `flightuq.deployment` (loaded when deploy's parser is built)."""

    def text() -> str:
        from flightuq.deployment.contingencies import CONTINGENCIES
        from flightuq.deployment.monitor import DEFAULT_THRESHOLD
        from flightuq.deployment.normalisation import METHODS

        return {
            "normalise": f"score scale: {', '.join(METHODS)} (z: standard deviations over the buffer, the "
            "paper's default; gamma: CDF of a Gamma fit, 0-1; minmax: over the scenario's field, 0-1, the "
            "paper's Figure 2; robust-minmax: over the field's 1st-99th percentiles, docs/aleatoric.md)",
            "threshold": "engage above this score (default: "
            + ", ".join(f"{k} {v:g}" for k, v in DEFAULT_THRESHOLD.items())
            + ")",
            "contingency": f"who flies while engaged: {', '.join(CONTINGENCIES)} (default: {{default}}; "
            "descend-uncertainty is the paper's heuristic)",
        }[name]

    return text


@dataclass
class DeployOptions:
    run: Path = _run()
    scenario: str | None = _run_scenario(
        "scenario to fly (default: the run's own; another one with the same observation size is the "
        "deployment case the monitor is for)"
    )
    backend: str = _backend()
    episodes: int = _episodes(10, "starts to fly, each twice (default: {default})")
    seed: int = _seed()
    channel: str = option(
        "both",
        f"uncertainty to watch: {', '.join(WATCHED)} (both: the larger score; default: {{default}}, the "
        "paper's 'restrict ... for all types of uncertainty')",
    )
    normalise: str = option("z", _deploy_help("normalise"))
    # None: DEFAULT_THRESHOLD[normalise]
    threshold: float | None = option(None, _deploy_help("threshold"), type=Number(0.0, strict=True))
    # None: half the threshold (monitor.DEFAULT_RELEASE_FRACTION)
    release: float | None = option(
        None, "return control below this score (default: half the threshold)", type=Number()
    )
    dwell: int = option(3, "decisions under --release before returning (default: {default})", type=COUNT)
    # None: the threshold is --threshold's; else the split-conformal one (deployment.calibration)
    false_alarm_rate: float | None = option(
        None,
        "instead of --threshold: the threshold that scores above it on at most this share of decisions of "
        "held-out flights of the policy on its own scenario (split conformal; in (0, 1), e.g. 0.05)",
        type=Number(),
    )
    contingency: str = option(DEPLOY_CONTINGENCY, _deploy_help("contingency"))
    out: Path | None = option(
        None,
        "output folder (default: RUN/deploy/<scenario>-<hash>-<backend>-seed<seed>-<contingency>-<channel>-"
        "<normalise>-t<threshold>-r<release>-d<dwell>, <hash> the resolved scenario's: another setting or an "
        "edited scenario file does not overwrite the last one's)",
        type=OUT_FOLDER,
    )
    recording: RecordingOptions = recording()
    on_switch: list[Callable[[SwitchEvent], None]] = field(default_factory=list)


def parse_grid(text: str) -> tuple[int, int]:
    """ "200x200" -> (200, 200): NLATxNLON (ranges checked by the workflow)."""
    from flightuq.errors import ConfigError

    shape = grid_shape(text)
    if shape is None:
        raise ConfigError(f"--grid {text}: must be NLATxNLON with two positive integers, e.g. 200x200")
    return shape


def parse_headings(text: str) -> int:
    from flightuq.errors import ConfigError

    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"--headings {text}: must be a positive integer") from None


def parse_bounds(text: str) -> tuple[float, float, float, float]:
    """ "-1,1,-0.5,3.5" -> (lat0, lat1, lon0, lon1) in degrees (ranges checked by the workflow)."""
    import math

    from flightuq.errors import ConfigError

    parts = text.split(",")
    allowed = "must be LAT0,LAT1,LON0,LON1: four numbers in degrees, e.g. -1,1,-0.5,3.5"
    if len(parts) != 4:
        raise ConfigError(f"--bounds {text}: {allowed}")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"--bounds {text}: {allowed}") from None
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--bounds {text}: {allowed}")
    return values  # type: ignore[return-value]


@dataclass
class FieldOptions:
    """`grid` is (n_lat, n_lon); `bounds` (lat0, lat1, lon0, lon1) in degrees, None: the scenario's area;
    `scenario` None: the run's own scenario."""

    run: Path = _run("training run folder (`flightuq train --out`)")
    channel: str = option("both", f"{'|'.join(WATCHED)} (default: {{default}})")
    grid: tuple[int, int] = option(
        (200, 200),
        "NLATxNLON grid points (default: {default})",
        parse=parse_grid,
        shown=lambda grid: f"{grid[0]}x{grid[1]}",
    )
    headings: int = option(36, "headings averaged per point (default: {default})", parse=parse_headings)
    bounds: tuple[float, float, float, float] | None = option(
        None,
        "area in degrees, e.g. --bounds -1,1,-0.5,3.5; default: the "
        "scenario's start, detectors and goal line with a 0.5 deg margin",
        metavar="LAT0,LAT1,LON0,LON1",
        parse=parse_bounds,
    )
    normalise: str = option(
        "none",
        f"{'|'.join(FIELD_NORMALISATIONS)}: the score shown (minmax: 0-1 over this field; robust-minmax: over its 1st-99th "
        "percentiles; z, gamma: over the "
        "run's replay buffer, RUN/normalisation.json, as `flightuq deploy`; default: {default}, raw u)",
    )
    scenario: str | None = _run_scenario("bundled name or .toml path (default: the run's own)")
    out: Path | None = option(None, "output folder (default: runs/field-<time>)", type=OUT_FOLDER)
    recording: RecordingOptions = recording()


@dataclass
class SweepOptions:
    config: Path = option(help="sweep config (.toml)", metavar="CONFIG", type=IN_FILE)
    # None: runs/sweep-<name>
    out: Path | None = option(None, "sweep folder (default: runs/sweep-<name>)", type=OUT_FOLDER)
    runs_on: str = _runs_on()
    workers: int | None = _workers()  # None: the cores this process may use
    address: str | None = _address()  # Ray: an existing cluster; None: a local instance
    cpus_per_run: float = _cpus_per_run()
    progress: bool = _progress()


def _seeds() -> Any:
    # None: the config's study.seeds (else its own seed lists); see flightuq/study/seed_axis.py
    return option(
        None,
        "seeds 0..N-1 of every run (default: the config's study.seeds); the control's replicates follow them",
        type=COUNT,
        metavar="N",
    )


def _report_only(help: str) -> Any:
    return option(None, help, metavar="DIR", type=IN_FOLDER)


@dataclass
class ReproduceOptions:
    scale: str = option(
        "quick",
        f"{' or '.join(STUDY_SCALES)} (quick: <= 15 min on 2 cores; paper: 3 seeds x 200 k steps, ~2 h 40 min; "
        "paper-1m: the paper's 1 M steps, days), or a study .toml (default: {default})",
    )  # a shipped study (STUDY_SCALES) or the path of a study .toml
    # The sweep folder (default runs/study-<name>); with report_only the report folder (default DIR/report).
    out: Path | None = option(None, "sweep folder (default runs/study-<name>)", type=OUT_FOLDER)
    report_only: Path | None = _report_only(
        "only rebuild figures and report from the finished sweep (or folder of run folders) DIR, into "
        "--out or DIR/report"
    )
    runs_on: str = _runs_on()
    workers: int | None = _workers()
    address: str | None = _address()
    cpus_per_run: float = _cpus_per_run()
    seeds: int | None = _seeds()
    deploy: bool = option(True, "skip finding 6's deployment", flag="--no-deploy", action="store_false")
    progress: bool = _progress()


@dataclass
class ExploreOptions:
    scale: str = option(
        "quick",
        f"{' or '.join(EXPLORE_SCALES)} (quick: <= 15 min on 2 cores, a pipeline check; full: 104 runs, 2 rungs x "
        "8 seeds), or a study .toml (default: {default})",
    )  # "quick", "full" or the path of a study .toml
    # The study folder (default runs/explore-<scale>); with report_only, the report's.
    out: Path | None = option(None, "study folder (default runs/explore-<scale>)", type=OUT_FOLDER)
    report_only: Path | None = _report_only(
        "only rebuild measures, figures and report from the finished study folder DIR, into --out or DIR"
    )
    runs_on: str = _runs_on()
    workers: int | None = _workers()
    address: str | None = _address()
    cpus_per_run: float = _cpus_per_run()
    seeds: int | None = _seeds()
    progress: bool = _progress()


SAFETY_SCALES = {"quick": "safety-quick", "full": "safety"}  # `flightuq safety --scale` -> studies/<file>


def parse_shift_names(text: str) -> tuple[str, ...]:
    """ "paper,ring" -> ("paper", "ring") (checked against the study's shifts by the workflow)."""
    from flightuq.errors import ConfigError

    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise ConfigError(f"--shifts {text}: must be shift names separated by commas, e.g. paper,ring")
    return names


@dataclass
class SafetyOptions:
    scale: str = option(
        "quick",
        f"{' or '.join(SAFETY_SCALES)} (quick: <= 8 min on 2 cores, a pipeline check; full: the design of "
        "docs/safety.md, <= 90 min), or a study .toml (default: {default})",
    )
    # The study folder (default runs/safety-<scale>); with report_only, the report's.
    out: Path | None = option(None, "study folder (default runs/safety-<scale>)", type=OUT_FOLDER)
    report_only: Path | None = _report_only(
        "only rebuild report.md, safety.json and the figures from the finished study folder DIR, into --out "
        "or DIR"
    )
    runs_on: str = _runs_on()  # where the agents train and the flights run
    workers: int | None = _workers()
    address: str | None = _address()
    cpus_per_run: float = _cpus_per_run()
    # None: every shift of the study
    shifts: tuple[str, ...] | None = option(
        None,
        "fly only these shifts, e.g. paper,ring (default: all)",
        metavar="NAMES",
        parse=parse_shift_names,
    )
    recording: RecordingOptions = recording()
    progress: bool = _progress()
