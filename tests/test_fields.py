"""Uncertainty fields: the grid mean over headings of the critics' uncertainty at the policy's action, its
fast paths (observations, the inference object on both backends) against the direct ones, and
`flightuq field`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.inference import PolicyInference, policy_uncertainty_source
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.torch_networks import module_tensors
from flightuq.agent.train import Trainer
from flightuq.cli import main
from flightuq.episodes.fields import (
    GridObserver,
    UncertaintyField,
    heading_angles,
    load_field,
    minmax,
    policy_field,
    save_field,
    scenario_grid,
    uncertainty_field,
)
from flightuq.scenario import load_scenario, parse_scenario
from flightuq.task.observation import Observer

torch.set_num_threads(1)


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
    for i in range(3):
        for j in range(4):
            obs = observer.observe(np.full(6, lat[i]), np.full(6, lon[j]), field.headings_deg)
            u_e, u_a = uncertainty(obs, policy(obs))
            assert np.isclose(field.u_e[i, j], u_e.mean()) and np.isclose(field.u_a[i, j], u_a.mean())
    np.testing.assert_allclose(field.headings_deg, [-180, -120, -60, 0, 60, 120])


def test_scenario_grid_covers_start_detectors_and_goal():
    lat, lon = scenario_grid(load_scenario("gauntlet"), n_lat=5, n_lon=7, margin_deg=0.25)
    assert lat[0] == -0.45 and lat[-1] == 0.45 and len(lat) == 5
    assert lon[0] == -0.25 and lon[-1] == 3.25 and len(lon) == 7


def _parallel_goal_scenario():
    data = load_scenario("gauntlet").to_dict()
    data["goal"] = {"line": "parallel", "at_deg": 1.0, "direction": "north"}
    return parse_scenario(data)


@pytest.mark.parametrize(
    "scenario", [load_scenario("gauntlet"), _parallel_goal_scenario()], ids=["two", "par"]
)
def test_grid_observations_equal_observe_on_every_cell_and_heading(scenario):
    """Geodesics once per cell, heading terms per (cell, heading) = `Observer.observe` on each triple."""
    lat, lon, headings = np.linspace(-0.6, 1.4, 5), np.linspace(-0.3, 3.2, 7), heading_angles(9)
    grid = GridObserver(scenario, lat, lon, headings)
    la, lo, hd = np.meshgrid(lat, lon, headings, indexing="ij")
    direct = Observer(scenario).observe(la.ravel(), lo.ravel(), hd.ravel())
    np.testing.assert_allclose(grid.observe(), direct, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(grid.observe(10, 17), direct[10 * 9 : 17 * 9], rtol=1e-6, atol=1e-6)


def test_policy_field_does_not_depend_on_the_batch():
    scenario = load_scenario("paper")
    lat, lon = np.linspace(-0.5, 0.5, 4), np.linspace(0.0, 3.0, 5)

    def source(obs):
        return obs[:, 5] ** 2 + obs[:, 6], np.abs(obs[:, 7]) * obs[:, 2]

    one = policy_field(source, scenario, lat, lon, headings=5, batch=1)
    big = policy_field(source, scenario, lat, lon, headings=5, batch=10_000)
    odd = policy_field(source, scenario, lat, lon, headings=5, batch=13)
    for f in (big, odd):
        np.testing.assert_allclose(f.u_e, one.u_e, rtol=1e-12)
        np.testing.assert_allclose(f.u_a, one.u_a, rtol=1e-12)


def formula_at_policy(sac: EnsembleSAC, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u_e, u_a) at (s, pi(s)) from the networks' weights, in float64 numpy."""
    t = {k: v.double().numpy() for k, v in module_tensors(sac).items()}
    x = obs.astype(np.float64)
    for i in range(len(sac.actor.hidden)):
        x = np.maximum(x @ t[f"actor.hidden.{i}.weight"].T + t[f"actor.hidden.{i}.bias"], 0.0)
    action = np.tanh(x @ t["actor.head.weight"][:1].T + t["actor.head.bias"][:1])
    layers = len(sac.critic.weights)
    mus, sigmas = [], []
    for i in range(sac.critic.ensemble_size):
        h = np.concatenate([obs, action], axis=1)
        for k in range(layers):
            h = h @ t[f"critic.weights.{k}"][i] + t[f"critic.biases.{k}"][i, 0]
            h = np.maximum(h, 0.0) if k < layers - 1 else h
        mus.append(h[:, 0])
        sigmas.append(np.log1p(np.exp(h[:, 1])) + sac.critic.sigma_min)
    return np.var(mus, axis=0), np.mean(np.square(sigmas), axis=0)


def both_backends(sac: EnsembleSAC, chunk_size: int | None = None) -> list[PolicyInference]:
    tensors = {k: v.numpy() for k, v in module_tensors(sac).items()}
    return [
        PolicyInference.of_sac(sac, chunk_size=chunk_size),
        PolicyInference.from_tensors(tensors, sac.obs_dim, sac.act_dim, sac.config, chunk_size=chunk_size),
    ]


@pytest.mark.parametrize("hidden", [(32, 32), (24, 16, 8)])
def test_inference_equals_the_formula_on_both_backends(hidden):
    """float32 networks on either backend, in chunks of 256, against the float64 formula."""
    sac = EnsembleSAC(8, 1, AgentConfig(ensemble_size=3, hidden_sizes=hidden, matmul_precision="float32"))
    obs = np.random.default_rng(0).normal(size=(700, 8)).astype(np.float32)
    want_e, want_a = formula_at_policy(sac, obs)
    for inference in both_backends(sac, chunk_size=256):
        got_e, got_a = inference.uncertainty_at(obs)
        np.testing.assert_allclose(got_e, want_e, rtol=1e-4, atol=1e-6 * float(np.abs(want_e).max()))
        np.testing.assert_allclose(got_a, want_a, rtol=1e-5)


def test_bfloat16_critics_agree_between_the_backends():
    """bfloat16 hidden matmuls: numpy rounds as torch does, the sums are float32 in each one's own order,
    so the two agree to that order (a bfloat16 rounding boundary crossed now and then moves a row)."""
    sac = EnsembleSAC(8, 1, AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), matmul_precision="bfloat16"))
    obs = np.random.default_rng(2).normal(size=(700, 8)).astype(np.float32)
    on_torch, on_numpy = both_backends(sac)
    assert on_torch.backend.bfloat16 and on_numpy.backend.bfloat16
    for got, want in zip(on_numpy.uncertainty_at(obs), on_torch.uncertainty_at(obs), strict=True):
        np.testing.assert_allclose(got, want, rtol=3e-3)
        assert np.median(np.abs(got / want - 1)) < 1e-5
    float32 = formula_at_policy(sac, obs)[0]  # without the rounding: further off than the two are
    assert np.median(np.abs(on_torch.uncertainty_at(obs)[0] / float32 - 1)) > 1e-4


def test_the_trainers_snapshot_source_is_the_torch_inference():
    sac = EnsembleSAC(8, 1, AgentConfig(ensemble_size=3, hidden_sizes=(16, 16), matmul_precision="float32"))
    source, name = policy_uncertainty_source(sac)
    obs = np.random.default_rng(1).normal(size=(5, 8)).astype(np.float32)
    assert name == "torch"
    for got, want in zip(source(obs), formula_at_policy(sac, obs), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-9)


def test_save_and_load_round_trip_atomically(tmp_path):
    f = UncertaintyField(np.arange(3.0), np.arange(4.0), heading_angles(4), np.ones((3, 4)), np.zeros((3, 4)))
    path = save_field(tmp_path / "f.npz", f, {"run": "x", "headings": 4}, normalised=np.full((3, 4), 0.5))
    back, meta, extra = load_field(path)
    np.testing.assert_array_equal(back.u_e, f.u_e)
    np.testing.assert_array_equal(back.headings_deg, f.headings_deg)
    assert meta == {"run": "x", "headings": 4} and set(extra) == {"normalised"}
    assert [p.name for p in tmp_path.iterdir()] == ["f.npz"]


def test_minmax_spans_zero_to_one_over_the_field():
    values = np.array([[2.0, 4.0], [np.nan, 6.0]])
    np.testing.assert_allclose(minmax(values), [[0.0, 0.5], [np.nan, 1.0]])
    np.testing.assert_array_equal(minmax(np.full((2, 2), 3.0)), np.zeros((2, 2)))


# ------------------------------------------------------------------------------------------------------
# flightuq field


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "tiny"
    agent = AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=200)
    config = TrainConfig(
        num_envs=2, total_steps=400, checkpoint_interval=400, log_interval=200, progress=False, agent=agent
    )
    Trainer(config, out).run()
    return out


def test_field_command_writes_npz_png_and_recording(tiny_run, tmp_path, capsys):
    out = tmp_path / "field"
    args = ["field", str(tiny_run), "--grid", "6x9", "--headings", "4", "--normalise", "minmax"]
    assert main([*args, "--channel", "aleatoric", "--bounds=-0.5,0.5,0,3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    field, meta, extra = load_field(out / "field.npz")
    assert field.u_e.shape == (6, 9) and len(field.headings_deg) == 4
    assert meta["channel"] == "aleatoric" and meta["grid"] == [6, 9] and meta["normalise"] == "minmax"
    assert (
        meta["bounds"] == [-0.5, 0.5, 0.0, 3.0] and meta["model_step"] == 400 and meta["evaluator"] == "torch"
    )
    np.testing.assert_allclose(extra["normalised"], minmax(field.u_a))

    from flightuq.agent import load_agent

    agent = load_agent(tiny_run)
    direct = uncertainty_field(
        agent.act, agent.uncertainty, load_scenario("paper"), field.lat_deg, field.lon_deg, 4
    )
    np.testing.assert_allclose(field.u_a, direct.u_a, rtol=1e-5)
    np.testing.assert_allclose(field.u_e, direct.u_e, rtol=1e-4, atol=1e-9)
    assert (out / "field.png").stat().st_size > 1000
    from support.readback import Recording

    entities = Recording(out / "field.rrd").entities()
    assert {"/fields/u_e", "/fields/u_a", "/fields/aleatoric_minmax"} <= set(entities)
    assert f"max {field.u_a.max():.4g}" in printed and str(out / "field.png") in printed


def test_z_scores_come_from_the_runs_buffer_statistics(tiny_run, tmp_path):
    out = tmp_path / "z"
    args = ["--grid", "4x5", "--headings", "3", "--normalise", "z", "--channel", "epistemic", "--no-record"]
    assert main(["field", str(tiny_run), *args, "--out", str(out)]) == 0
    field, meta, extra = load_field(out / "field.npz")
    params = meta["normaliser"]["epistemic"]
    assert meta["normaliser"]["method"] == "z" and (tiny_run / "normalisation.json").is_file()
    np.testing.assert_allclose(extra["normalised"], (field.u_e - params["mean"]) / params["std"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "200"], "--grid 200: must be NLATxNLON"),
        (["--grid", "1x5"], "--grid 1x5: each of NLATxNLON must be an integer in 2.."),
        (["--bounds", "0,1,2"], "--bounds 0,1,2: must be LAT0,LAT1,LON0,LON1"),
        (["--bounds=1,0,0,3"], "--bounds 1,0,0,3: LAT0,LAT1,LON0,LON1 with -90 <= LAT0 < LAT1 <= 90"),
        (["--channel", "fear"], "--channel fear: must be one of epistemic, aleatoric, both"),
        (["--normalise", "log"], "--normalise log: must be one of none, minmax, robust-minmax, z, gamma"),
        (["--headings", "0"], "--headings 0: must be an integer in 1..360"),
    ],
)
def test_bad_field_arguments_are_one_line_exit_2_and_write_nothing(tiny_run, tmp_path, capsys, args, message):
    before = sorted(p.name for p in tiny_run.iterdir())
    assert main(["field", str(tiny_run), *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists() and sorted(p.name for p in tiny_run.iterdir()) == before


def test_unknown_run_folder_is_one_line_exit_2(tmp_path, capsys):
    assert main(["field", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "RUN " in err and "no such run folder" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
    assert main(["field", str(tmp_path), "--out", str(tmp_path / "o")]) == 2  # a folder, but no run
    assert "not a flightuq run folder" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_metadata_is_json_with_what_was_computed(tiny_run, tmp_path):
    out = tmp_path / "f"
    assert (
        main(["field", str(tiny_run), "--grid", "3x4", "--headings", "2", "--no-record", "--out", str(out)])
        == 0
    )
    with np.load(out / "field.npz") as data:
        meta = json.loads(str(data["metadata"]))
        assert "normalised" not in data.files
    assert {"run", "model_step", "channel", "grid", "headings", "normalise", "bounds", "wall_time_s"} <= set(
        meta
    )
    assert not (out / "field.rrd").exists()
