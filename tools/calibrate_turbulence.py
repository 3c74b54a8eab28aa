"""Calibrate the kinematic model's turbulence against JSBSim: writes flightuq/dynamics/turbulence_response.json.

For each supported aircraft (its bundled scenario, no wind), JSBSim with flightuq's autopilot flies episodes of
random heading commands, uniform in [-max, max] deg, in its MIL-F-8785C Dryden turbulence at each level 1-7, and
in calm air (level 0). Every decision is predicted by the still-air kinematic model from JSBSim's own state at
the start of that decision (as tools/calibrate_turn.py does); the residual is JSBSim's end minus the prediction:
the heading, and the position along the heading at the decision's start and to its right. The calm residual is
the model's own error (the turn lag's approximation, the autopilot's small offsets); turbulence adds to it, so
per level sd = sqrt(max(var_level - var_calm, 0)). An upset is a JSBSim guard failure: the rate is upsets per
decision flown (the failing decision counts as flown), with a Wilson 95 % interval; an episode ends at an upset,
so at a level that upsets quickly the spreads come from the decisions flown before it (`residual_decisions`).
Dryden turbulence is correlated over L/V (1750 ft / 50 m/s ≈ 11 s for the c172p), so consecutive decisions are
not independent: the lag-1 autocorrelation of the residuals within an episode is reported beside the spreads.

    python tools/calibrate_turbulence.py [--decisions 800] [--episode 30] [--seed 0] [--aircraft c172p 737]

800 decisions per level and aircraft (16 conditions, 12 800 decisions) take about 4-5 minutes on one core. The output is written
atomically (a temporary file, then a rename) and a Markdown table printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import jsbsim
import numpy as np

from flightuq.dynamics.aircraft import BUNDLED_SCENARIO, SUPPORTED_AIRCRAFT
from flightuq.dynamics.jsbsim_fdm import JSBSimDynamics
from flightuq.dynamics.kinematic import KinematicModel
from flightuq.dynamics.state import FLIGHT_FIELDS, AircraftState
from flightuq.dynamics.weather import without_weather
from flightuq.geodesy import inverse, wrap_deg
from flightuq.scenario import MAX_SEVERITY_LEVEL, Scenario, Turbulence, load_scenario

OUTPUT = Path(__file__).resolve().parents[1] / "flightuq" / "dynamics" / "turbulence_response.json"
LEVELS = tuple(range(MAX_SEVERITY_LEVEL + 1))  # 0 is calm: the kinematic model's own residual
Z95 = 1.959963984540054


@dataclasses.dataclass
class Flown:
    """One level's decisions: completed ones (start state, command, end) and the count of upsets."""

    starts: np.ndarray  # (n, 6): FLIGHT_FIELDS at each completed decision's start
    changes: np.ndarray  # (n,)
    ends: np.ndarray  # (n, 3): lat, lon, heading at its end
    episode: np.ndarray  # (n,): the episode it belongs to
    decisions: int  # flown, upsets included
    upsets: int
    reasons: dict[str, int]
    upset_after: list[int]  # decisions completed before each upset
    peaks: (
        np.ndarray
    )  # (n, 3): each completed decision's largest altitude error (m), airspeed error (m/s), bank


def in_turbulence(scenario: Scenario, level: int) -> Scenario:
    """The scenario without wind or zones, with turbulence `level` everywhere."""
    return dataclasses.replace(without_weather(scenario), turbulence=Turbulence(level))


def fly_level(scenario: Scenario, level: int, decisions: int, episode: int, seed: int) -> Flown:
    """Fly JSBSim episodes of up to `episode` decisions at `level` until `decisions` have been flown."""
    rng = np.random.default_rng([seed, level, SUPPORTED_AIRCRAFT.index(scenario.aircraft.model)])
    dyn = JSBSimDynamics(in_turbulence(scenario, level))
    limit = scenario.action.max_heading_change_deg
    starts, changes, ends, episodes, peaks = [], [], [], [], []
    flown = upsets = 0
    reasons: dict[str, int] = {}
    upset_after: list[int] = []
    k = 0
    while flown < decisions:
        s = dyn.reset(0.0, 0.0, float(rng.uniform(-180.0, 180.0)), seed=int(rng.integers(1, 2**31 - 1)))
        for j in range(min(episode, decisions - flown)):
            change = float(rng.uniform(-limit, limit))
            start = [s.scalar(f) for f in FLIGHT_FIELDS]
            s = dyn.step(np.array([change]))
            flown += 1
            if (reason := s.failure[0]) is not None:
                upsets += 1
                reasons[reason] = reasons.get(reason, 0) + 1
                upset_after.append(j)
                break
            starts.append(start)
            changes.append(change)
            ends.append([s.scalar("lat_deg"), s.scalar("lon_deg"), s.scalar("heading_deg")])
            episodes.append(k)
            p = dyn.peaks
            peaks.append([p.altitude_error_m, p.airspeed_error_mps, p.bank_deg])
        k += 1
    return Flown(
        np.array(starts).reshape(-1, 6),
        np.array(changes),
        np.array(ends).reshape(-1, 3),
        np.array(episodes, dtype=np.int64),
        flown,
        upsets,
        reasons,
        upset_after,
        np.array(peaks).reshape(-1, 3),
    )


def residuals(scenario: Scenario, flown: Flown) -> dict[str, np.ndarray]:
    """JSBSim's end minus the still-air kinematic prediction from JSBSim's start: heading (deg), along and
    cross (m, in the frame of the start heading, cross positive to the right)."""
    model = KinematicModel(without_weather(scenario))
    start = AircraftState(*(flown.starts[:, i].copy() for i in range(6)))
    pred = model.propagate(start, flown.changes.copy())
    dist, az = inverse(pred.lat_deg, pred.lon_deg, flown.ends[:, 0].copy(), flown.ends[:, 1].copy())
    rel = np.radians(az - flown.starts[:, 2])
    return {
        "heading": wrap_deg(flown.ends[:, 2] - pred.heading_deg),
        "along": dist * np.cos(rel),
        "cross": dist * np.sin(rel),
    }


def lag1_autocorr(x: np.ndarray, episode: np.ndarray) -> float | None:
    """Correlation of consecutive residuals within an episode (pooled mean); None with too few pairs."""
    same = episode[1:] == episode[:-1]
    if same.sum() < 10:
        return None
    d = x - x.mean()
    return float(np.sum(d[1:][same] * d[:-1][same]) / np.sum(d * d) * len(x) / same.sum())


def _hold_p95(flown: Flown) -> dict[str, float | None]:
    """95th percentiles of the completed decisions' largest hold errors and bank (how hard the autopilot works)."""
    if len(flown.peaks) < 2:
        return {"altitude_error_m": None, "airspeed_error_mps": None, "bank_deg": None}
    p95 = np.percentile(flown.peaks, 95, axis=0)
    return {"altitude_error_m": _r(p95[0], 1), "airspeed_error_mps": _r(p95[1], 2), "bank_deg": _r(p95[2], 1)}


def wilson(k: int, n: int) -> tuple[float, float]:
    """Wilson score 95 % interval for a binomial rate k / n."""
    p, z2 = k / n, Z95 * Z95
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _r(x: float | None, digits: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), digits)


def _sd(x: np.ndarray) -> float | None:
    return float(np.std(x)) if len(x) > 1 else None


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if len(x) > 1 else None


def calibrate(model: str, decisions: int, episode: int, seed: int) -> dict[str, Any]:
    scenario = load_scenario(BUNDLED_SCENARIO[model])
    ac = scenario.aircraft
    raw: dict[int, tuple[Flown, dict[str, np.ndarray]]] = {}
    for level in LEVELS:
        t = time.perf_counter()
        flown = fly_level(scenario, level, decisions, episode, seed)
        raw[level] = (flown, residuals(scenario, flown))
        print(
            f"  {model} level {level}: {flown.decisions} decisions, {flown.upsets} upsets "
            f"({time.perf_counter() - t:.0f} s)",
            flush=True,
        )
    calm_flown, calm = raw[0]
    if calm_flown.upsets:
        raise RuntimeError(f"{model}: JSBSim failed in calm air ({calm_flown.reasons})")
    calm_var = {k: float(np.var(v)) for k, v in calm.items()}
    levels: dict[str, Any] = {}
    for level in LEVELS[1:]:
        flown, res = raw[level]
        row: dict[str, Any] = {}
        for key, name, unit in (
            ("heading", "heading", "deg"),
            ("along", "along", "m"),
            ("cross", "cross", "m"),
        ):
            sd = _sd(res[key])
            row[f"sd_{name}_{unit}"] = (
                None if sd is None else _r(math.sqrt(max(sd * sd - calm_var[key], 0.0)))
            )
        lo, hi = wilson(flown.upsets, flown.decisions)
        row.update(
            upset_per_decision=_r(flown.upsets / flown.decisions, 5),
            upset_ci95=[_r(lo, 5), _r(hi, 5)],
            decisions=flown.decisions,
            upsets=flown.upsets,
            upset_reasons=flown.reasons,
            median_decisions_before_upset=_r(np.median(flown.upset_after), 1) if flown.upset_after else None,
            residual_decisions=len(flown.changes),
            lag1_autocorr_heading=_r(lag1_autocorr(res["heading"], flown.episode)),
            lag1_autocorr_cross=_r(lag1_autocorr(res["cross"], flown.episode)),
            lag1_autocorr_along=_r(lag1_autocorr(res["along"], flown.episode)),
            raw_sd_heading_deg=_r(_sd(res["heading"])),
            raw_sd_along_m=_r(_sd(res["along"])),
            raw_sd_cross_m=_r(_sd(res["cross"])),
            mean_heading_deg=_r(_mean(res["heading"])),
            mean_along_m=_r(_mean(res["along"])),
            mean_cross_m=_r(_mean(res["cross"])),
            hold_p95=_hold_p95(flown),
        )
        levels[str(level)] = row
    return {
        "scenario": BUNDLED_SCENARIO[model],
        "conditions": {
            "altitude_m": ac.altitude_m,
            "airspeed_mps": ac.airspeed_mps,
            "decision_interval_s": scenario.timing.decision_interval_s,
            "max_heading_change_deg": scenario.action.max_heading_change_deg,
            "turn_lag_s": scenario.kinematic.turn_lag_s,
        },
        "calm": {
            "decisions": calm_flown.decisions,
            "sd_heading_deg": _r(np.std(calm["heading"])),
            "sd_along_m": _r(np.std(calm["along"])),
            "sd_cross_m": _r(np.std(calm["cross"])),
            "mean_heading_deg": _r(np.mean(calm["heading"])),
            "mean_along_m": _r(np.mean(calm["along"])),
            "mean_cross_m": _r(np.mean(calm["cross"])),
            "lag1_autocorr_heading": _r(lag1_autocorr(calm["heading"], calm_flown.episode)),
            "lag1_autocorr_cross": _r(lag1_autocorr(calm["cross"], calm_flown.episode)),
            "hold_p95": _hold_p95(calm_flown),
        },
        "levels": levels,
        "method": {
            "tool": "tools/calibrate_turbulence.py",
            "decisions_per_level": decisions,
            "episode_decisions": episode,
            "seed": seed,
            "jsbsim": jsbsim.__version__,
        },
    }


def write_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write JSON to a temporary file beside `path`, then rename it over `path`: readers never see half."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def markdown(results: dict[str, Any]) -> str:
    lines = [
        "| aircraft | level | sd heading deg | sd along m | sd cross m | upsets / decision (95 %) "
        "| decisions (residuals) | lag-1 heading | lag-1 cross |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def cell(x: Any, fmt: str) -> str:
        return "–" if x is None else format(x, fmt)

    for model, entry in results.items():
        c = entry["calm"]
        lines.append(
            f"| {model} | 0 (calm, model's own) | {c['sd_heading_deg']:.2f} | {c['sd_along_m']:.1f} "
            f"| {c['sd_cross_m']:.1f} | 0 | {c['decisions']} ({c['decisions']}) "
            f"| {cell(c['lag1_autocorr_heading'], '.2f')} | {cell(c['lag1_autocorr_cross'], '.2f')} |"
        )
        for level, r in entry["levels"].items():
            lo, hi = r["upset_ci95"]
            lines.append(
                f"| {model} | {level} | {cell(r['sd_heading_deg'], '.2f')} | {cell(r['sd_along_m'], '.1f')} "
                f"| {cell(r['sd_cross_m'], '.1f')} | {r['upset_per_decision']:.3f} ({lo:.3f}–{hi:.3f}) "
                f"| {r['decisions']} ({r['residual_decisions']}) | {cell(r['lag1_autocorr_heading'], '.2f')} "
                f"| {cell(r['lag1_autocorr_cross'], '.2f')} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=800, help="decisions flown per level and aircraft")
    parser.add_argument("--episode", type=int, default=30, help="decisions per episode (fewer on an upset)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--aircraft", nargs="+", choices=SUPPORTED_AIRCRAFT, default=list(SUPPORTED_AIRCRAFT))
    parser.add_argument("--output", type=Path, default=OUTPUT)
    args = parser.parse_args(argv)
    t = time.perf_counter()
    results = {model: calibrate(model, args.decisions, args.episode, args.seed) for model in args.aircraft}
    write_atomic(args.output, results)
    print(markdown(results))
    print(f"\nwrote {args.output} in {time.perf_counter() - t:.0f} s")


if __name__ == "__main__":
    main()
