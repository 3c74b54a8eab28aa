"""The [study] table of a safety study config (studies/safety.toml): episodes, shifts, arms.

Every bad key or value is one `ConfigError` line naming the file, the key and what is allowed, raised before
anything is trained or flown (`SafetyDesign.from_table`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightuq.channels import WATCHED
from flightuq.errors import ConfigError, FlightUQError
from flightuq.registration import BACKENDS
from flightuq.study.statistics import check_alpha

POLICY = "policy"
BASELINE = "baseline"
MONITOR = "monitor"
RANDOM = "random"
CONFORMAL = "conformal"
KINDS = (POLICY, BASELINE, MONITOR, RANDOM, CONFORMAL)
CALIBRATION = "calibration"  # the held-out in-distribution flights' pseudo-shift (a cell folder name)
CALIBRATED_CONTINGENCY = "baseline"
DWELL = 3  # decisions under release before control returns (deploy's default)

STUDY_KEYS = (
    "description",
    "episodes",
    "episode_seed",
    "jsbsim_episodes",
    "calibration_episodes",
    "calibration_seed",
    "normalise",
    "channels",
    "alphas",
    "calibrated_channel",
    "horizons",
    "recorded_pairs",
    "monitor",
    "shift",
)
SHIFT_KEYS = ("name", "scenario", "set", "backend", "arms", "moved", "observed")
MONITOR_KEYS = ("contingency", "thresholds")


@dataclass(frozen=True)
class Arm:
    """One way of flying a start: `kind` and, for the monitored kinds, what the monitor watches."""

    kind: str
    channel: str = ""
    contingency: str = ""
    threshold: float = math.nan  # z-score (monitor, random); NaN for conformal (calibrated per agent)
    alpha: float = math.nan  # conformal

    @property
    def name(self) -> str:
        if self.kind in (POLICY, BASELINE):
            return self.kind
        if self.kind == CONFORMAL:
            return f"{CONFORMAL}-{self.channel}-a{self.alpha:g}"
        return f"{self.kind}-{self.channel}-{self.contingency}-t{self.threshold:g}"

    @property
    def monitored(self) -> bool:
        return self.kind in (MONITOR, CONFORMAL)

    @property
    def control_of(self) -> str | None:
        """The monitored arm whose measured switching a random control copies."""
        if self.kind != RANDOM:
            return None
        return f"{MONITOR}-{self.channel}-{self.contingency}-t{self.threshold:g}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "channel": self.channel,
            "contingency": self.contingency,
            "threshold": None if math.isnan(self.threshold) else self.threshold,
            "alpha": None if math.isnan(self.alpha) else self.alpha,
        }


@dataclass(frozen=True)
class Shift:
    name: str
    scenario: str
    changes: dict[str, Any] = field(default_factory=dict)
    backend: str = "kinematic"
    arms: tuple[str, ...] | None = None  # None: every arm
    moved: str = ""
    observed: str = ""


@dataclass(frozen=True)
class SafetyDesign:
    source: str
    description: str
    episodes: int
    episode_seed: int
    jsbsim_episodes: int
    calibration_episodes: int
    calibration_seed: int
    normalise: str
    channels: tuple[str, ...]
    alphas: tuple[float, ...]
    calibrated_channel: str
    horizons: tuple[int, ...]
    recorded_pairs: int
    monitors: tuple[tuple[str, tuple[float, ...]], ...]
    shifts: tuple[Shift, ...]

    @property
    def arms(self) -> tuple[Arm, ...]:
        """Every arm, in flying order: a random control after the monitored arm it copies."""
        arms = [Arm(POLICY), Arm(BASELINE)]
        for contingency, thresholds in self.monitors:
            for channel in self.channels:
                arms += [Arm(MONITOR, channel, contingency, t) for t in thresholds]
        arms += [Arm(RANDOM, a.channel, a.contingency, a.threshold) for a in arms if a.kind == MONITOR]
        arms += [
            Arm(CONFORMAL, self.calibrated_channel, CALIBRATED_CONTINGENCY, alpha=a) for a in self.alphas
        ]
        return tuple(arms)

    def arms_of(self, shift: Shift) -> tuple[Arm, ...]:
        return self.arms if shift.arms is None else tuple(a for a in self.arms if a.name in shift.arms)

    def episodes_of(self, shift: Shift) -> int:
        return self.jsbsim_episodes if shift.backend == "jsbsim" else self.episodes

    def shift(self, name: str) -> Shift:
        for s in self.shifts:
            if s.name == name:
                return s
        raise ConfigError(f"shift {name!r}: unknown; the study's shifts are {', '.join(self.names)}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.shifts)

    @classmethod
    def from_table(cls, table: dict[str, Any], source: Path | str) -> SafetyDesign:
        where = f"{source}: study."

        def fail(key: str, what: str) -> None:
            raise ConfigError(f"{where}{key}: {what}")

        _known(table, STUDY_KEYS, "", fail)
        ints = {
            "episodes": (1, 200),
            "episode_seed": (0, 100_000),
            "jsbsim_episodes": (0, 2),
            "calibration_episodes": (1, 200),
            "calibration_seed": (0, 200_000),
            "recorded_pairs": (0, 3),
        }
        values: dict[str, Any] = {}
        for key, (minimum, default) in ints.items():
            v = table.get(key, default)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                fail(key, f"must be an integer >= {minimum} (got {v!r})")
            values[key] = v
        from flightuq.deployment.contingencies import CONTINGENCIES

        normalise = table.get("normalise", "z")
        if normalise != "z":
            fail("normalise", f"must be z: the study's thresholds are z-scores (got {normalise!r})")
        channels = _strings(table.get("channels", list(WATCHED)), "channels", WATCHED, fail)
        calibrated = table.get("calibrated_channel", "both")
        if calibrated not in WATCHED:
            fail("calibrated_channel", f"must be one of {', '.join(WATCHED)} (got {calibrated!r})")
        alphas = table.get("alphas", [0.01, 0.05, 0.1])
        if not isinstance(alphas, list):
            fail("alphas", f"must be a list of numbers in (0, 1) (got {alphas!r})")
        alphas = tuple(check_alpha(a, f"{where}alphas") for a in alphas)
        horizons = table.get("horizons", [5, 20])
        if (
            not isinstance(horizons, list)
            or not horizons
            or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in horizons)
        ):
            fail("horizons", f"must be a non-empty list of integers >= 1 (got {horizons!r})")
        monitors = []
        raw_monitors = table.get("monitor", [])
        if not isinstance(raw_monitors, list) or not all(isinstance(m, dict) for m in raw_monitors):
            fail("monitor", "must be an array of tables ([[study.monitor]])")
        for i, m in enumerate(raw_monitors):
            _known(m, MONITOR_KEYS, f"monitor[{i}].", fail)
            contingency = m.get("contingency")
            if contingency not in CONTINGENCIES:
                fail(
                    f"monitor[{i}].contingency",
                    f"must be one of {', '.join(CONTINGENCIES)} (got {contingency!r})",
                )
            thresholds = m.get("thresholds")
            if not isinstance(thresholds, list) or not thresholds:
                fail(f"monitor[{i}].thresholds", "must be a non-empty list of z-score thresholds > 0")
            for t in thresholds:
                if isinstance(t, bool) or not isinstance(t, int | float) or not (math.isfinite(t) and t > 0):
                    fail(f"monitor[{i}].thresholds", f"must be finite numbers > 0 (got {t!r})")
            monitors.append((contingency, tuple(float(t) for t in thresholds)))
        description = table.get("description", "")
        if not isinstance(description, str):
            fail("description", "must be a string")
        design = cls(
            source=str(source),
            description=description,
            normalise=normalise,
            channels=channels,
            alphas=alphas,
            calibrated_channel=calibrated,
            horizons=tuple(horizons),
            monitors=tuple(monitors),
            shifts=(),
            **values,
        )
        shifts = _shifts(table.get("shift"), {a.name for a in design.arms}, fail)
        return cls(**{**design.__dict__, "shifts": shifts})


def _shifts(raw: Any, arm_names: set[str], fail: Any) -> tuple[Shift, ...]:
    if not isinstance(raw, list) or not raw or not all(isinstance(s, dict) for s in raw):
        fail("shift", "must be a non-empty array of tables ([[study.shift]])")
    out: list[Shift] = []
    for i, s in enumerate(raw):
        at = f"shift[{i}]."
        _known(s, SHIFT_KEYS, at, fail)
        name = s.get("name")
        if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_." for c in name):
            fail(f"{at}name", "must be a non-empty name of letters, digits, '-', '_' or '.'")
        if name in [x.name for x in out] or name == CALIBRATION:
            fail(f"{at}name", f"{name!r} is used twice or reserved")
        scenario = s.get("scenario")
        if not isinstance(scenario, str) or not scenario:
            fail(f"{at}scenario", "must be a bundled scenario name or a .toml path")
        changes = s.get("set", {})
        if not isinstance(changes, dict):
            fail(
                f"{at}set", "must be a table of scenario keys, e.g. { detectors = [{ lat_deg = 0.0, ... }] }"
            )
        backend = s.get("backend", "kinematic")
        if backend not in BACKENDS:
            fail(f"{at}backend", f"must be one of {', '.join(sorted(BACKENDS))} (got {backend!r})")
        arms = s.get("arms")
        if arms is not None:
            if not isinstance(arms, list) or not arms:
                fail(f"{at}arms", "must be a non-empty list of arm names")
            unknown = [a for a in arms if a not in arm_names]
            if unknown:
                fail(
                    f"{at}arms",
                    f"unknown arm {unknown[0]!r}; the design's arms are {', '.join(sorted(arm_names))}",
                )
            if POLICY not in arms:
                fail(f"{at}arms", "must include 'policy' (every difference is taken against it)")
        texts = {}
        for key in ("moved", "observed"):
            texts[key] = s.get(key, "")
            if not isinstance(texts[key], str):
                fail(f"{at}{key}", "must be a string")
        shift = Shift(name, scenario, changes, backend, None if arms is None else tuple(arms), **texts)
        from flightuq.study.safety.shifts import shift_scenario

        try:
            shift_scenario(shift)
        except FlightUQError as e:
            fail(f"{at}set" if changes else f"{at}scenario", str(e))
        out.append(shift)
    return tuple(out)


def _strings(value: Any, key: str, allowed: tuple[str, ...], fail: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(v in allowed for v in value):
        fail(key, f"must be a non-empty list of {', '.join(allowed)} (got {value!r})")
    return tuple(value)


def _known(data: dict[str, Any], allowed: tuple[str, ...], where: str, fail: Any) -> None:
    for k in data:
        if k not in allowed:
            fail(f"{where}{k}", f"unknown key; allowed: {', '.join(allowed)}")


def check_shift(name: str, design: SafetyDesign, option: str = "--shift") -> Shift:
    """The shift `name` of the design, or a one-line error naming the option and the shifts there are."""
    try:
        return design.shift(name)
    except ConfigError:
        raise ConfigError(f"{option} {name}: unknown shift; allowed: {', '.join(design.names)}") from None


def load_design(path: Path, text: str | None = None) -> SafetyDesign:
    """The design of the safety config at `path` (or of its `text`, as a Ray worker gets it)."""
    import tomllib

    from flightuq.fileio import read_text

    try:
        data = tomllib.loads(read_text(path) if text is None else text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    return SafetyDesign.from_table(data.get("study", {}), path)
