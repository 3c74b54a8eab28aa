"""The batched monitor and the calibrated threshold with a (tiny) trained agent: the batch against the
single-episode loop per aircraft, and `flightuq deploy --false-alarm-rate` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from support.tiny_run import train_tiny_run

from flightuq.channels import scores
from flightuq.cli import main
from flightuq.deployment import (
    BatchMonitor,
    Normaliser,
    buffer_stats,
    conformal_threshold,
    fly_monitored_batch,
    monitored_controller,
)
from flightuq.deployment.calibration import CALIBRATION_FLIGHTS, CALIBRATION_SEED
from flightuq.episodes.loop import fly_episode
from flightuq.registration import KINEMATIC_ID, make_vector_env
from flightuq.scenario import load_scenario, parse_scenario

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-4  # relative: float32 networks, rows summed in another order by another kernel


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return train_tiny_run(tmp_path_factory.mktemp("runs") / "tiny")


def short_paper(decisions: int):
    data = load_scenario("paper").to_dict()
    data["timing"]["max_decisions"] = decisions
    return parse_scenario(data)


@pytest.mark.parametrize("contingency", ["descend-uncertainty", "confident-action"])
def test_the_batch_flies_as_the_single_loop_with_a_trained_agent(run, contingency):
    """Values to float32 tolerance, outcomes and switch steps exactly, where no score lies within that
    tolerance of a threshold.

    Not bit for bit: the single loop scores one row (plus its probe rows) per forward, the batch all
    aircraft's rows together, and a matrix product of another shape may take another BLAS kernel that
    sums in another order (which one depends on the CPU), so scores and actions agree to float32 rounding.
    A score that close to a threshold could then switch in one loop and not in the other; the test picks
    thresholds that no score of the single loop comes near, and says so when none is found."""
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.deployment.sources import AgentSource

    agent = load_agent(run)
    source, policy = AgentSource(agent), AgentController(agent)
    u_e, u_a = source(agent.buffer_observations())
    normaliser = Normaliser.from_params("z", buffer_stats(u_e), buffer_stats(u_a))
    scenario, m, seed = short_paper(30), 4, 21
    buffer_scores = scores("both", *normaliser.score(u_e, u_a))
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    chosen = None
    for q in (0.7, 0.8, 0.6, 0.9, 0.5):
        engage = float(np.quantile(buffer_scores, q))
        monitor = {"channel": "both", "engage": engage, "release": engage - 0.3, "dwell": 2}
        controller = monitored_controller(
            scenario, source, normaliser, policy=policy, contingency=contingency, **monitor
        )
        single = [fly_episode(env, controller, index=i, seed=seed + i) for i in range(m)]
        watched = np.concatenate([scores("both", ep.u_e_norm[:-1], ep.u_a_norm[:-1]) for ep in single])
        margin = min(np.abs(watched - t).min() for t in (monitor["engage"], monitor["release"]))
        if margin > 100 * TOLERANCE * max(1.0, np.abs(watched).max()) and any(ep.events for ep in single):
            chosen = monitor
            break
    env.close()
    assert chosen is not None, "no threshold with switches and no score near it: change the candidates"
    venv = make_vector_env(KINEMATIC_ID, m, scenario)
    try:
        batched = fly_monitored_batch(
            venv,
            scenario,
            policy=policy,
            source=source,
            normaliser=normaliser,
            gate=BatchMonitor(**chosen),
            contingency=contingency,
            seed=seed,
        )
    finally:
        venv.close()
    for a, b in zip(single, batched, strict=True):
        assert (a.outcome, a.decisions, a.seed) == (b.outcome, b.decisions, b.seed)
        assert list(a.controller) == list(b.controller)
        assert [(e.step, e.from_controller, e.to_controller, e.channel) for e in a.events] == [
            (e.step, e.from_controller, e.to_controller, e.channel) for e in b.events
        ]
        # descend-uncertainty's central differences (u 1 km north minus u 1 km south) magnify the float32
        # rounding of u into its action: 1e-3 of the full turn is 0.02 deg, 1e-5 deg of position ~1 m.
        for name, atol in (("lat_deg", 1e-5), ("lon_deg", 1e-5), ("heading_deg", 2e-2), ("action", 1e-3)):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=0, atol=atol, err_msg=name)
        for name in ("u_e", "u_a"):
            np.testing.assert_allclose(
                getattr(b, name), getattr(a, name), rtol=TOLERANCE, atol=1e-6, err_msg=name
            )
        for name in ("u_e_norm", "u_a_norm"):  # z-scores pass 0: compared on their own scale
            np.testing.assert_allclose(
                getattr(b, name), getattr(a, name), rtol=0, atol=TOLERANCE, err_msg=name
            )


def test_deploy_false_alarm_rate_takes_the_threshold_from_held_out_flights(run, tmp_path, capsys):
    scenario = tmp_path / "short.toml"
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    scenario.write_text(
        text.replace("max_decisions = 800", "max_decisions = 15").replace('"paper"', '"short"')
    )
    out = tmp_path / "deploy"
    args = [
        "deploy",
        str(run),
        "--scenario",
        str(scenario),
        "--episodes",
        "2",
        "--no-record",
        "--out",
        str(out),
    ]
    assert main([*args, "--false-alarm-rate", "0.05"]) == 0
    printed = capsys.readouterr().out
    doc = json.loads((run / "normalisation.json").read_text())
    [(key, flights)] = doc["calibration"].items()
    assert key.startswith("paper-") and key.endswith("/flightuq/HeadingKinematic-v0")
    assert flights["seeds"] == [CALIBRATION_SEED, CALIBRATION_SEED + CALIBRATION_FLIGHTS - 1]
    assert flights["flights"] == CALIBRATION_FLIGHTS and flights["decisions"] == len(flights["u_e"])
    # The threshold is the conformal quantile of the stored flights' watched z-scores.
    z = Normaliser.from_params("z", doc["epistemic"], doc["aleatoric"])
    watched = scores("both", *z.score(np.array(flights["u_e"]), np.array(flights["u_a"])))
    entry = flights["thresholds"]["z/both/0.05"]
    assert entry["threshold"] == conformal_threshold(watched, 0.05)
    assert entry["achieved_false_alarm_rate"] == np.mean(watched > entry["threshold"]) <= 0.05
    report = json.loads((out / "deploy.json").read_text())
    assert report["monitor"]["threshold"] == entry["threshold"] and report["calibration"]["alpha"] == 0.05
    assert report["calibration"]["flights"]["seeds"] == flights["seeds"]
    md = (out / "deploy.md").read_text()
    assert f"alarms on {entry['achieved_false_alarm_rate']:.2%}" in md and "alarms on" in printed
    # A second rate reuses the flights (the file keeps one set) and records its own threshold.
    assert main([*args, "--false-alarm-rate", "0.1", "--release", "-5"]) == 0
    doc = json.loads((run / "normalisation.json").read_text())
    assert list(doc["calibration"]) == [key] and set(doc["calibration"][key]["thresholds"]) == {
        "z/both/0.05",
        "z/both/0.1",
    }
    assert json.loads((out / "deploy.json").read_text())["monitor"]["release"] == -5.0
    capsys.readouterr()
    bad = [
        (["--false-alarm-rate", "1.5"], "--false-alarm-rate 1.5: must be a rate in (0, 1)"),
        (["--false-alarm-rate", "0"], "--false-alarm-rate 0.0: must be a rate in (0, 1)"),
        (
            ["--false-alarm-rate", "0.1", "--threshold", "2"],
            "--threshold 2: --false-alarm-rate sets the threshold",
        ),
        (
            ["--false-alarm-rate", "0.1", "--seed", str(CALIBRATION_SEED - 1)],
            f"--seed {CALIBRATION_SEED - 1}: with --episodes 2",
        ),
        (["--false-alarm-rate", "0.00001"], "--false-alarm-rate 1e-05: "),
    ]
    for extra, message in bad:
        assert main([*args, *extra]) == 2, extra
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and err.startswith(f"flightuq deploy: error: {message}"), err
