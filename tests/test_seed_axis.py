"""Seeds as a study's axis: `--seeds N` and study.seeds set the seed lists, the control's replicates follow
them, bad values are one-line errors; the trainer records each evaluation's due step."""

from __future__ import annotations

import json
import tomllib

import pytest

from flightuq.errors import ConfigError
from flightuq.study.grid import load_plan
from flightuq.study.seed_axis import expand, seeded_config

CONFIG = """
[sweep]
name = "tiny"
[train]
scenario = "paper"
total_steps = 1000
[grid]
seed = [0]
[[group]]
name = "main"
grid = { lambda_e = [0.0, 1e-3] }
[[group]]
name = "extended"
grid = { lambda_e = [10.0], seed = [0] }
[study]
seeds = 2
replicates = 1
"""


def test_the_seed_count_sets_every_group_without_its_own_seeds_and_the_replicates_follow(tmp_path):
    source = tmp_path / "tiny.toml"
    source.write_text(CONFIG)
    plan = load_plan(seeded_config(source, None, tmp_path / "study"))
    seeds = {(r.group, r.config.agent.lambda_e): set() for r in plan.runs}
    for r in plan.runs:
        seeds[(r.group, r.config.agent.lambda_e)].add(r.config.agent.seed)
    assert seeds == {
        ("main", 0.0): {0, 1},
        ("main", 1e-3): {0, 1},
        ("extended", 10.0): {0},  # listed its own
        ("replicates", 0.0): {2},  # the control of "main", at the next seed
    }
    override = load_plan(seeded_config(source, 4, tmp_path / "four"))
    assert {r.config.agent.seed for r in override.runs if r.group == "replicates"} == {4}
    assert len(override.runs) == 4 * 2 + 1 + 1
    # The expanded config is what the sweep keeps: written once, the same again on a resume.
    path = tmp_path / "four" / "study.toml"
    text = path.read_text()
    seeded_config(source, 4, tmp_path / "four")
    assert path.read_text() == text and tomllib.loads(text)["study"]["seeds"] == 4
    # Another seed count on the same folder is refused before anything is written over.
    with pytest.raises(ConfigError) as refused:
        seeded_config(source, 3, tmp_path / "four")
    assert str(refused.value) == (
        f"{path}: this folder's study was set up from another config or seed count (study.seeds 4, now 3); "
        "resume it with the settings it was started with, or give another --out"
    )
    assert path.read_text() == text


def test_a_config_without_a_seed_axis_is_used_as_it_is(tmp_path):
    source = tmp_path / "plain.toml"
    source.write_text(CONFIG.split("[study]")[0])
    assert seeded_config(source, None, tmp_path / "x") == source and not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("study", "message"),
    [
        ({"seeds": 0}, "study.seeds: must be an integer >= 1 (got 0)"),
        ({"replicates": -1}, "study.replicates: must be an integer >= 0 (got -1)"),
        (
            {"replicates": 1, "replicate_group": "nope"},
            "study.replicate_group: no group 'nope'; groups: main",
        ),
    ],
)
def test_bad_seed_settings_are_one_line_errors(study, message):
    with pytest.raises(ConfigError, match="^x.toml: " + message.replace("(", r"\(").replace(")", r"\)")):
        expand({"grid": {"seed": [0]}, "study": study}, "x.toml")


def test_the_trainer_records_the_step_each_evaluation_was_due_at(tmp_path):
    from flightuq.agent.config import AgentConfig, TrainConfig
    from flightuq.agent.train import train

    config = TrainConfig(
        num_envs=3,
        total_steps=70,
        eval_interval=20,
        eval_episodes=2,
        log_interval=20,
        checkpoint_interval=70,
        agent=AgentConfig(learning_starts=100, batch_size=8, hidden_sizes=(8, 8)),
        progress=False,
    )
    train(config, tmp_path / "run")
    records = [json.loads(line) for line in (tmp_path / "run" / "evals.jsonl").read_text().splitlines()]
    # Three aircraft: steps 21, 42, 60 are the first boundaries past 20, 40, 60.
    assert [(r["step"], r["due_step"]) for r in records] == [(21, 20), (42, 40), (60, 60)]
