"""The deploy figure: the field behind the tracks, and beside it the score the monitor compared with the
threshold along each flown track, read back from the matplotlib figure against the episodes' own records."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import torch
from matplotlib.collections import LineCollection, QuadMesh
from support.tiny_run import train_tiny_run

from flightuq.agent import load_agent
from flightuq.channels import scores
from flightuq.controllers.agent import AgentController
from flightuq.deployment import Normaliser, buffer_stats, monitored_controller
from flightuq.deployment.figure import deployment_figure, flown_scores, plot_deployment
from flightuq.deployment.sources import AgentSource
from flightuq.episodes.fields import policy_field
from flightuq.episodes.loop import fly_episode
from flightuq.figures.overlays import controller_color
from flightuq.registration import KINEMATIC_ID
from flightuq.scenario import load_scenario, parse_scenario

torch.set_num_threads(1)
THRESHOLD = 0.5


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Two monitored episodes of the tiny agent on a shortened paper scenario, z, a low threshold so that
    the contingency flies part of them."""
    import gymnasium as gym

    run = train_tiny_run(tmp_path_factory.mktemp("runs") / "tiny")
    agent = load_agent(run)
    source = AgentSource(agent)
    u_e, u_a = source(agent.buffer_observations())
    normaliser = Normaliser.from_params("z", buffer_stats(u_e), buffer_stats(u_a))
    data = load_scenario("paper").to_dict()
    data["timing"]["max_decisions"] = 40
    scenario = parse_scenario(data)
    controller = monitored_controller(
        scenario,
        source,
        normaliser,
        policy=AgentController(agent),
        channel="both",
        engage=THRESHOLD,
        release=THRESHOLD / 2,
        contingency="baseline",
    )
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    episodes = [fly_episode(env, controller, index=k, seed=k) for k in range(2)]
    env.close()
    return source, normaliser, scenario, episodes


def test_the_score_panel_draws_each_track_s_compared_score_coloured_by_who_flew(flown):
    source, normaliser, scenario, episodes = flown
    assert {str(c) for e in episodes for c in e.controller} == {"policy", "baseline"}  # both fly
    lat = np.linspace(-0.5, 0.5, 5)
    lon = np.linspace(0.0, 3.0, 7)
    field = policy_field(source, scenario, lat, lon, headings=4).scored(normaliser.score)
    fig = deployment_figure(field, scenario, "both", episodes, THRESHOLD, "z", "title")
    ax_map, ax_score = fig.axes[:2]
    mesh = [c for c in ax_map.collections if isinstance(c, QuadMesh)]
    assert len(mesh) == 1 and np.isfinite(np.asarray(mesh[0].get_array())).all()
    lines = [c for c in ax_score.collections if isinstance(c, LineCollection)]
    assert len(lines) == len(episodes)
    for episode, line in zip(episodes, lines, strict=True):
        want = np.asarray(scores("both", episode.u_e_norm, episode.u_a_norm), np.float64)
        np.testing.assert_array_equal(flown_scores(episode, "both"), want)
        # one segment a decision; the state the episode ended in is not scored (NaN), and matplotlib keeps
        # only the finite end of the segment into it
        assert np.isnan(want[-1]) and np.isfinite(want[:-1]).all()
        segments = line.get_segments()
        assert len(segments) == len(want) - 1
        whole = np.array(segments[:-1])
        np.testing.assert_allclose(whole[:, 0, 1], want[:-2])  # from each decision's score
        np.testing.assert_allclose(whole[:, 1, 1], want[1:-1])  # to the next one's
        steps = np.arange(len(want) - 2)
        np.testing.assert_array_equal(whole[:, :, 0], np.column_stack([steps, steps + 1]))
        colours = [tuple(c) for c in line.get_colors()]
        expected = [matplotlib.colors.to_rgba(controller_color(str(c))) for c in episode.controller[:-1]]
        assert colours == [tuple(c) for c in expected[: len(segments)]]
    threshold = [ln for ln in ax_score.get_lines() if ln.get_linestyle() == "--"]
    assert len(threshold) == 1 and set(threshold[0].get_ydata()) == {THRESHOLD}
    assert "decision" in ax_score.get_xlabel() and "z" in ax_score.get_ylabel()


def test_plot_deployment_writes_the_two_panel_png(flown, tmp_path):
    source, normaliser, scenario, episodes = flown
    out = plot_deployment(
        source, normaliser, "both", scenario, episodes, tmp_path / "f" / "deploy.png", THRESHOLD
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.image import imread

    height, width, _ = imread(out).shape
    assert width > 1.5 * height  # two panels side by side
    assert [p.name for p in out.parent.iterdir()] == ["deploy.png"]  # no temp file left


def test_an_episode_flown_without_scores_draws_no_score_line(flown):
    *_, episodes = flown
    bare = episodes[0]
    bare.u_e_norm = None
    assert flown_scores(bare, "epistemic") is None
