"""Calibrated thresholds: the monitor's threshold from a target false-alarm rate (split conformal).

The threshold for the watched channel is `conformal_threshold` of its per-decision scores on held-out
in-distribution flights of the policy: the policy alone on the scenario it trained on, on its own backend,
`CALIBRATION_FLIGHTS` episodes reset with seeds `CALIBRATION_SEED`, +1, ... (kept out of every deployment's
evaluation seeds: a deploy whose seeds meet them is refused). So a decision of a fresh in-distribution
flight scores above it with probability <= alpha. The guarantee is per decision, and decisions of one flight
are not independent of each other: it holds for a decision drawn from a fresh flight, on average over
flights, not for every flight.

The flights' raw (u_e, u_a) per decision are kept in RUN/normalisation.json under "calibration" (with the
scenario, backend, seeds and count), so another scale, channel or alpha reuses them; each threshold taken is
recorded beside them with its alpha, scale, channel and the false-alarm rate it achieves on those flights.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flightuq.channels import scores
from flightuq.deployment.monitor import DEFAULT_RELEASE_FRACTION
from flightuq.deployment.normalisation import Normaliser, conformal_threshold
from flightuq.errors import ConfigError

CALIBRATION_SEED = 1_000_000  # the held-out flights' first reset seed
CALIBRATION_FLIGHTS = 20  # ~7000 decisions on the paper scenario: alpha down to ~1e-3 is attainable


def calibration_seeds(flights: int = CALIBRATION_FLIGHTS) -> range:
    return range(CALIBRATION_SEED, CALIBRATION_SEED + flights)


def check_disjoint(seed: int, episodes: int, flights: int = CALIBRATION_FLIGHTS) -> None:
    """ConfigError when the evaluation seeds seed .. seed + episodes - 1 meet the calibration seeds."""
    held_out = calibration_seeds(flights)
    if seed < held_out.stop and held_out.start < seed + episodes:
        raise ConfigError(
            f"--seed {seed}: with --episodes {episodes} the evaluation seeds meet the calibration flights' "
            f"seeds {held_out.start}-{held_out.stop - 1} of --false-alarm-rate; use seeds below {held_out.start}"
        )


def fly_calibration(
    env_id: str, scenario: Any, policy: Any, source: Any, flights: int = CALIBRATION_FLIGHTS
) -> dict[str, Any]:
    """The policy alone on `flights` held-out episodes of `scenario` (batched); their per-decision raw
    (u_e, u_a) at (s, pi(s)) and where they came from."""
    from flightuq.deployment.batched import fly_alone_batch
    from flightuq.registration import make_vector_env

    seeds = calibration_seeds(flights)
    env = make_vector_env(env_id, flights, scenario)
    try:
        episodes = fly_alone_batch(env, scenario, policy, source=source, seed=seeds.start)
    finally:
        env.close()
    u_e = np.concatenate([ep.u_e[: ep.decisions] for ep in episodes])
    u_a = np.concatenate([ep.u_a[: ep.decisions] for ep in episodes])
    return {
        "scenario": scenario.name,
        "backend": env_id,
        "seeds": [seeds.start, seeds.stop - 1],
        "flights": flights,
        "decisions": len(u_e),
        "actions": "the policy alone, deterministic; u at (s, pi(s)) of every decision",
        "u_e": [float(v) for v in u_e],
        "u_a": [float(v) for v in u_a],
        "thresholds": {},
    }


def calibrated_threshold(
    flights: dict[str, Any], normaliser: Normaliser, channel: str, alpha: float, scale: str | None = None
) -> dict[str, Any]:
    """The conformal threshold on `flights`' scores of `channel` under `normaliser`, with the false-alarm
    rate it achieves on them (the share of their decisions scoring above it); recorded in `flights` under
    "<scale>/<channel>/<alpha>", `scale` naming the normaliser (default its method; a min-max one should add
    the scenario whose field it spans)."""
    s_e, s_a = normaliser.score(
        np.asarray(flights["u_e"], np.float64), np.asarray(flights["u_a"], np.float64)
    )
    watched = np.asarray(scores(channel, s_e, s_a), dtype=np.float64)
    threshold = conformal_threshold(watched, alpha)
    if not math.isfinite(threshold):
        raise ConfigError(
            f"--false-alarm-rate {alpha:g}: {len(watched)} calibration decisions cannot promise it (needs at "
            f"least {math.ceil(1 / alpha) - 1}); use a larger rate"
        )
    entry = {
        "alpha": alpha,
        "normalise": normaliser.method,
        "channel": channel,
        "threshold": threshold,
        "decisions": len(watched),
        "achieved_false_alarm_rate": float(np.mean(~(watched <= threshold))),  # NaN scores alarm
    }
    flights["thresholds"][f"{scale or normaliser.method}/{channel}/{alpha:g}"] = entry
    return entry


def release_for(method: str, engage: float, release: float | None) -> float:
    """The release threshold beside a calibrated `engage`: as given (checked), else DEFAULT_RELEASE_FRACTION
    of the way from `engage` toward 0 (half the threshold when it is positive, as for a given one)."""
    if release is None:
        release = engage - DEFAULT_RELEASE_FRACTION * abs(engage)
    if not (math.isfinite(release) and release <= engage):
        raise ConfigError(
            f"--release {release:g}: must be <= the calibrated threshold ({engage:.4g}) (hysteresis band)"
        )
    if method in ("gamma", "minmax") and release <= 0 < engage:
        raise ConfigError(
            f"--release {release:g}: {method} scores are >= 0, so it must be in (0, {engage:.4g}]"
        )
    return float(release)
