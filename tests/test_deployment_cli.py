"""`flightuq deploy` end to end on both backends with a tiny agent, its normalisation file against a direct
computation on the run's buffer, the agent as uncertainty source, and the bad inputs (exit 2, one line,
nothing written)."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from support.readback import Recording
from support.tiny_run import train_tiny_run

from flightuq.cli import main
from flightuq.run_files import BUFFER_FILE, MODEL_FILE
from flightuq.workflows import deploy as deploy_workflow

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return train_tiny_run(tmp_path_factory.mktemp("runs") / "tiny")


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory) -> Path:
    """paper.toml with 5 s decisions and 12 of them: a JSBSim flight takes a fraction of a second."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    assert tomllib.loads(text)["timing"]["decision_interval_s"] == 20.0
    text = text.replace("decision_interval_s = 20.0", "decision_interval_s = 5.0")
    text = text.replace("max_decisions = 800", "max_decisions = 12").replace(
        'name = "paper"', 'name = "short"'
    )
    path = tmp_path_factory.mktemp("scenarios") / "short.toml"
    path.write_text(text)
    return path


def listing(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_file_names_match_the_trainer():
    assert (deploy_workflow.MODEL_FILE, deploy_workflow.BUFFER_FILE) == (MODEL_FILE, BUFFER_FILE)


def test_normalisation_file_against_the_buffer_at_the_policy_action(run):
    from flightuq.agent import load_agent
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.sources import AgentSource

    agent = load_agent(run)
    source = AgentSource(agent)
    nf = NormalisationFile(run, run / MODEL_FILE, run / BUFFER_FILE)
    doc = nf.ensure(source, agent.buffer_observations, step=agent.step)
    obs = agent.buffer_observations()
    # Directly: the critics at (s, pi(s)) through the module forward, not the stored exploratory actions, in
    # float32 as the source scores (sources.py); the agent's own critic runs at the run's matmul precision.
    agent.agent.critic.hidden_matmul_dtype = None
    u_e, u_a = agent.uncertainty(obs, agent.act(obs))
    assert doc["computed_from"]["rows"] == len(obs)
    assert doc["epistemic"]["mean"] == pytest.approx(float(np.mean(u_e)), rel=1e-3)
    assert doc["epistemic"]["std"] == pytest.approx(float(np.std(u_e)), rel=1e-3)
    assert doc["aleatoric"]["mean"] == pytest.approx(float(np.mean(u_a)), rel=1e-4)
    stored_e, _ = agent.uncertainty(obs, agent.buffer_env_actions())
    assert abs(doc["epistemic"]["mean"] - float(np.mean(stored_e))) > 1e-6  # it is not the stored actions
    # The source's single rows agree with its batches.
    single = np.array([source(o[None])[0][0] for o in obs[:20]])
    np.testing.assert_allclose(single, source(obs[:20])[0], rtol=1e-3)
    risk, ce, ca = source.candidates(obs[:3], agent.act(obs[:3]))
    np.testing.assert_allclose(ce, source(obs[:3])[0], rtol=1e-3)
    assert risk.shape == (3,) and np.all(ca > 0)


def test_deploy_end_to_end_on_the_kinematic_backend(run, short_scenario, tmp_path, capsys):
    out = tmp_path / "kin"
    # A low Gamma threshold: the tiny agent hands over at once and rarely gets control back.
    args = ["deploy", str(run), "--scenario", str(short_scenario), "--episodes", "2", "--out", str(out)]
    args += ["--contingency", "descend-uncertainty"]
    assert (
        main([*args, "--normalise", "gamma", "--threshold", "0.05", "--release", "0.02", "--dwell", "1"]) == 0
    )
    text = capsys.readouterr().out
    assert "| policy alone |" in text and "| monitored |" in text and "policy -> descend-uncertainty" in text
    report = json.loads((out / "deploy.json").read_text())
    assert report["monitor"] == {
        "channel": "both",
        "normalise": "gamma",
        "threshold": 0.05,
        "release": 0.02,
        "dwell": 1,
        "contingency": "descend-uncertainty",
    }
    alone, monitored = report["summary"]["policy_only"], report["summary"]["monitored"]
    assert alone["decisions_by_controller"].keys() == {"policy"} and alone["switches_per_episode"] == 0
    assert monitored["decisions_by_controller"].get("descend-uncertainty", 0) > 0
    for row in report["episodes_detail"]:
        assert row["policy_only"]["seed"] == row["monitored"]["seed"] == row["episode"]  # the same starts
        first = row["monitored"]["switches"][0]
        assert first["to"] == "descend-uncertainty" and first["values"]["threshold"] == 0.05
        assert first["values"]["score"] > 0.05 and first["lat_deg"] is not None
    assert (out / "deploy.md").read_text().startswith("| episode |")
    assert (out / "figure2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and report["figure"].endswith(
        "figure2.png"
    )
    # The recording: both flights, the monitored one's controller lane, normalised series and switches.
    recording = Recording(out / "deploy.rrd")
    for row in report["episodes_detail"]:
        key = f"monitored/ep{row['episode']:04d}"
        switches = row["monitored"]["switches"]
        _, states = recording.rows(f"/controller/{key}", "StateChange:state")
        assert [s[0] for s in states] == [e["to"] for e in switches]  # the first decision is a switch here
        steps, threshold = recording.scalars(f"/series/threshold/{key}")
        assert np.all(threshold[:-1] == 0.05) and len(steps) == row["monitored"]["decisions"] + 1
        _, score = recording.scalars(f"/series/u_e_norm/{key}")
        assert score[0] == pytest.approx(switches[0]["values"]["u_e_norm"], rel=1e-6)
        logged = [e for e in recording.text_logs(f"/events/{key}") if e["event"] == "switch"]
        assert [(e["step"], e["to_controller"]) for e in logged] == [(e["step"], e["to"]) for e in switches]
        assert f"/map/tracks/policy-only/ep{row['episode']:04d}" in recording.entities("/map/tracks")
    assert (run / "normalisation.json").is_file()


def test_deploy_is_the_same_for_the_same_seed_and_flies_jsbsim(run, short_scenario, tmp_path):
    from flightuq.workflows.common import RecordingOptions
    from flightuq.workflows.deploy import DeployOptions, deploy

    def flown(backend: str, out: str, contingency: str = "descend-uncertainty"):
        options = DeployOptions(
            run=run,
            scenario=str(short_scenario),
            backend=backend,
            episodes=1,
            seed=5,
            normalise="gamma",
            threshold=0.05,
            release=0.02,
            dwell=1,
            contingency=contingency,
            out=tmp_path / out,
            recording=RecordingOptions(record=False),
        )
        return deploy(options, say=lambda _: None)

    a, b = flown("kinematic", "a"), flown("kinematic", "b")
    for x, y in zip(a.monitored + a.policy_only, b.monitored + b.policy_only, strict=True):
        np.testing.assert_array_equal(x.lat_deg, y.lat_deg)
        assert list(x.controller) == list(y.controller)
        assert [e.to_dict() for e in x.switch_events()] == [e.to_dict() for e in y.switch_events()]
    jsb = flown("jsbsim", "j")
    assert jsb.report["backend"] == "jsbsim" and jsb.monitored[0].decisions >= 1
    assert jsb.monitored[0].u_e_norm is not None and jsb.monitored[0].events
    confident = flown("kinematic", "c", "confident-action")
    # release 0.02: no candidate is that confident, so confident-action falls back every decision.
    assert set(confident.monitored[0].controller) == {"descend-uncertainty"}
    assert confident.report["monitor"]["contingency"] == "confident-action"


def test_bad_input_exits_2_with_one_line_and_writes_nothing(run, tmp_path, capsys):
    no_buffer = tmp_path / "no-buffer"
    no_buffer.mkdir()
    shutil.copy(run / MODEL_FILE, no_buffer / MODEL_FILE)
    no_model = tmp_path / "no-model"
    no_model.mkdir()
    shutil.copy(run / BUFFER_FILE, no_model / BUFFER_FILE)
    cases = [
        ([str(tmp_path / "missing")], "RUN", "no such run folder"),
        ([str(no_buffer)], "RUN", f"no {BUFFER_FILE}"),
        ([str(no_model)], "RUN", f"no {MODEL_FILE}"),
        ([str(run), "--threshold", "0"], "--threshold 0", "must be a finite number > 0"),
        ([str(run), "--threshold", "nan"], "--threshold nan", "must be a finite number > 0"),
        ([str(run), "--threshold", "1", "--release", "2"], "--release 2.0", "must be <= the threshold"),
        ([str(run), "--channel", "loud"], "--channel loud", "epistemic, aleatoric, both"),
        ([str(run), "--contingency", "pray"], "--contingency pray", "descend-uncertainty, confident-action"),
        ([str(run), "--normalise", "log"], "--normalise log", "z, gamma, minmax"),
        ([str(run), "--scenario", "gauntlet"], "--scenario gauntlet", "observations of 11 values"),
    ]
    before = listing(run)
    for args, option, allowed in cases:
        out = tmp_path / "out"
        assert main(["deploy", *args, "--out", str(out)]) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and err.startswith(f"flightuq deploy: error: {option}"), err
        assert allowed in err, err
        assert not out.exists()
    assert listing(run) == before
    assert sorted(p.name for p in no_buffer.iterdir()) == [MODEL_FILE]
