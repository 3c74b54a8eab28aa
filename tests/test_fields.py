"""Uncertainty fields: the grid mean over headings of the critics' uncertainty at the policy's action."""

from __future__ import annotations

import numpy as np

from flightuq.episodes.fields import scenario_grid, uncertainty_field
from flightuq.scenario import load_scenario
from flightuq.task.observation import Observer


def test_field_is_the_heading_mean_at_each_grid_point():
    scenario = load_scenario("paper")

    def policy(obs):  # turn toward the goal: a function of the heading columns only
        return np.clip(obs[:, 3:4], -1, 1)

    def uncertainty(obs, action):  # synthetic critics: depend on distance to the detector, heading, action
        return obs[:, 5] * (1.0 + obs[:, 0] ** 2) + action[:, 0] ** 2, obs[:, 2] + 0.1 * obs[:, 1]

    lat, lon = np.array([-0.2, 0.0, 0.3]), np.array([0.5, 1.5, 2.5, 3.0])
    field = uncertainty_field(policy, uncertainty, scenario, lat, lon, headings=6, batch=7)
    assert field.u_e.shape == field.u_a.shape == (3, 4)
    observer = Observer(scenario)
    for i, j in [(0, 0), (1, 1), (2, 3)]:
        obs = observer.observe(np.full(6, lat[i]), np.full(6, lon[j]), field.headings_deg)
        u_e, u_a = uncertainty(obs, policy(obs))
        assert np.isclose(field.u_e[i, j], u_e.mean()) and np.isclose(field.u_a[i, j], u_a.mean())
    np.testing.assert_allclose(field.headings_deg, [-180, -120, -60, 0, 60, 120])


def test_scenario_grid_covers_start_detectors_and_goal():
    lat, lon = scenario_grid(load_scenario("gauntlet"), n_lat=5, n_lon=7, margin_deg=0.25)
    assert lat[0] == -0.45 and lat[-1] == 0.45 and len(lat) == 5
    assert lon[0] == -0.25 and lon[-1] == 3.25 and len(lon) == 7
