"""Synthetic episodes with the shape of real ones, for the recording tests: a flight from the scenario's
start towards the goal, with uncertainties that switch the controller when u_e crosses a threshold and a
reward split into terms. Deterministic for a given seed."""

from __future__ import annotations

import numpy as np

from flightuq import geodesy
from flightuq.episodes.episode import Episode
from flightuq.recording.content.geometry import geodesic_distance_m
from flightuq.scenario import Scenario


def synthetic_episode(
    scenario: Scenario, n_steps: int, *, seed: int = 0, threshold: float = 0.6, step_m: float | None = None
) -> Episode:
    """`n_steps` states flying roughly toward the goal, with random heading wobble and a smooth u_e."""
    rng = np.random.default_rng(seed)
    dt = scenario.timing.decision_interval_s
    step_m = step_m if step_m is not None else scenario.aircraft.airspeed_mps * dt
    lat = np.empty(n_steps)
    lon = np.empty(n_steps)
    heading = np.empty(n_steps)
    lat[0], lon[0] = float(np.mean(scenario.start.lat_deg)), float(np.mean(scenario.start.lon_deg))
    heading[0] = scenario.goal.heading_deg + rng.uniform(-30.0, 30.0)
    for i in range(1, n_steps):
        heading[i] = (
            heading[i - 1] + rng.uniform(-1.0, 1.0) * 0.25 * scenario.action.max_heading_change_deg + 180.0
        ) % 360.0 - 180.0
        lat[i], lon[i], _ = geodesy.forward(lat[i - 1], lon[i - 1], heading[i - 1], step_m)
    p_d = np.zeros(n_steps)
    nearest = np.full(n_steps, np.inf)
    for d in scenario.detectors:
        dist = geodesic_distance_m(lat, lon, np.full(n_steps, d.lat_deg), np.full(n_steps, d.lon_deg))
        p_d = np.maximum(p_d, np.exp(-((dist / d.range_m) ** 2)))
        nearest = np.minimum(nearest, dist)
    phase = rng.uniform(0, 2 * np.pi)
    u_e_norm = np.clip(
        0.5 + 0.45 * np.sin(np.arange(n_steps) / 15.0 + phase) + rng.normal(0, 0.03, n_steps), 0.0, 1.0
    )
    u_a_norm = np.clip(0.3 + 0.6 * p_d + rng.normal(0, 0.03, n_steps), 0.0, 1.0)
    controller = np.where(u_e_norm > threshold, "heuristic", "policy")
    turn = (np.r_[np.diff(heading), 0.0] + 180.0) % 360.0 - 180.0
    heading_term = np.exp(
        -(
            (
                ((heading - scenario.goal.heading_deg + 180.0) % 360.0 - 180.0)
                / scenario.reward.heading_scale_deg
            )
            ** 2
        )
    )
    detection_penalty = -0.5 * p_d
    return Episode(
        step=np.arange(n_steps),
        sim_time_s=np.arange(n_steps) * dt,
        lat_deg=lat,
        lon_deg=lon,
        heading_deg=heading,
        altitude_m=scenario.aircraft.altitude_m + rng.normal(0, 2.0, n_steps),
        airspeed_mps=scenario.aircraft.airspeed_mps + rng.normal(0, 0.3, n_steps),
        p_d=p_d,
        reward=heading_term + detection_penalty,
        controller=controller,
        action=np.clip(turn / scenario.action.max_heading_change_deg, -1.0, 1.0),
        bank_deg=np.clip(2.0 * turn, -30.0, 30.0),
        nearest_detector_m=nearest,
        u_e=u_e_norm * 0.8,
        u_a=u_a_norm * 2.5,
        u_e_norm=u_e_norm,
        u_a_norm=u_a_norm,
        threshold=np.full(n_steps, threshold),
        reward_terms={"heading": heading_term, "detection_penalty": detection_penalty},
        outcome="truncated",
        seed=seed,
    )


def synthetic_field(
    scenario: Scenario, shape: tuple[int, int] = (24, 40), *, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat_grid, lon_grid, values): a bump around the first detector plus a north-south gradient, so
    a flipped image is visibly wrong."""
    rng = np.random.default_rng(seed)
    det = scenario.detectors[0]
    lat = np.linspace(det.lat_deg - 0.5, det.lat_deg + 0.5, shape[0])
    lon = np.linspace(det.lon_deg - 1.0, det.lon_deg + 1.0, shape[1])
    glat, glon = np.meshgrid(lat, lon, indexing="ij")
    bump = np.exp(-(((glat - det.lat_deg) / 0.2) ** 2 + ((glon - det.lon_deg) / 0.3) ** 2))
    values = bump + 0.5 * (glat - lat.min()) / (lat.max() - lat.min()) + rng.normal(0, 0.01, glat.shape)
    return lat, lon, values
