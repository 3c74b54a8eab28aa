"""The main job on the default scenario, end to end in a few minutes on 2 cores.

1. train a small uncertainty-aware agent (ensemble distributional SAC, λ_e annealed) on the kinematic model;
2. evaluate it over 100 episodes with random start headings (success / detection rates, mean u_e, u_a);
3. fly a few episodes with it on the kinematic model and one on JSBSim, recorded for Rerun with the critics'
   u_e and u_a at every decision;
4. deploy it behind the uncertainty monitor where it has not trained (`paper-north`, the start 1.5° north):
   the same starts with and without the monitor, switches to the baseline controller and back, and Figure 2.

`controller` "train" (the default) trains; a run folder uses a run trained earlier; "baseline" flies the
built-in baseline instead.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from flightuq.fileio import atomic_write
from flightuq.scenario import load_scenario
from flightuq.workflows.common import check_episodes, run_folder, viewer_hint
from flightuq.workflows.options import DemoOptions

if TYPE_CHECKING:
    from flightuq.agent import TrainConfig

SHOWN = (
    "success_rate",
    "detection_rate",
    "truncation_rate",
    "mean_return",
    "mean_closest_approach_m",
    "mean_u_e",
    "mean_u_a",
)


def demo(options: DemoOptions, say: Callable[[str], None] = print) -> Path:
    """Run the demo; returns its folder."""
    # Here, not at the top: the workflows import their options, whose module the command line loads.
    from flightuq.controllers import BUILT_IN, load_controller
    from flightuq.episodes.summary import outcome_table
    from flightuq.workflows.fly import fly_and_record

    check_episodes(options.episodes)
    options.recording.check()
    scenario = load_scenario(options.scenario)
    spec = options.controller
    trained = spec == "train"
    if trained:
        check_learns(options)
    # A given controller is loaded (and checked against the scenario) before anything is written.
    controller = None if trained else load_controller(spec, scenario)
    folder = run_folder(options.out, "demo")
    if trained:
        spec = str(train_and_evaluate(options, folder, say))
        controller = load_controller(spec, scenario)
    else:
        say(f"flying {spec} (no training)")
    say(f"\n{'[3/4] ' if trained else ''}{options.episodes} recorded episodes on the kinematic model\n")
    episodes, first = fly_and_record(
        scenario, controller, "kinematic", options.episodes, options.seed, folder, options.recording, "demo"
    )
    say(outcome_table(episodes))
    recordings = [first]
    if options.jsbsim:
        say("\nand one on JSBSim (c172p flight dynamics with flightuq's autopilot)\n")
        jsb, path = fly_and_record(
            scenario,
            controller,
            "jsbsim",
            1,
            options.seed,
            folder,
            options.recording,
            "demo-jsbsim",
            "episodes-jsbsim.rrd",
        )
        say(outcome_table(jsb))
        recordings.append(path)
    if options.deploy_scenario is not None and spec not in BUILT_IN:
        recordings.append(deploy_step(options, Path(spec), folder, say))
    say(f"\nrun folder: {folder}")
    if options.recording.record:
        say("open the recordings: " + "  ".join(viewer_hint(p) for p in recordings if p))
    return folder


def demo_config(options: DemoOptions) -> TrainConfig:
    """The demo agent's training config."""
    from flightuq.agent import AgentConfig, TrainConfig

    return TrainConfig(
        scenario=options.scenario,
        total_steps=options.steps,
        agent=AgentConfig(seed=options.seed, lambda_e=options.lambda_e),
    ).validate()


def check_learns(options: DemoOptions) -> None:
    """--steps at or below the agent's learning_starts would train an agent that learned nothing: refused
    before anything is written."""
    from flightuq.agent.config import nothing_learned
    from flightuq.errors import ConfigError

    why = nothing_learned(demo_config(options), starts="the agent's learning_starts")
    if why is not None:
        raise ConfigError(why)


def train_and_evaluate(options: DemoOptions, folder: Path, say: Callable[[str], None] = print) -> Path:
    """Train the demo agent into folder/agent and evaluate it; returns the run folder."""
    from flightuq.agent import load_agent
    from flightuq.agent.train import train
    from flightuq.episodes.evaluation import evaluate_policy, evaluation_seed

    run_dir = folder / "agent"
    config = demo_config(options)
    say(
        f"[1/4] training the ensemble distributional SAC agent for {options.steps} steps "
        f"(λ_e = {options.lambda_e:g}, annealed) -> {run_dir}\n"
    )
    train(config, run_dir)
    agent = load_agent(run_dir)
    say(f"\n[2/4] evaluating over {options.eval_episodes} episodes with random start headings\n")
    result = evaluate_policy(
        agent.act,
        config.env_id,
        options.scenario,
        options.eval_episodes,
        seed=evaluation_seed(options.seed),
        uncertainty=agent.uncertainty,
    )
    atomic_write(folder / "evaluation.json", json.dumps(result, indent=2) + "\n")
    say("\n".join(f"  {k:24s} {result[k]:.4g}" for k in SHOWN if result.get(k) is not None))
    return run_dir


def deploy_step(
    options: DemoOptions, run: Path, folder: Path, say: Callable[[str], None] = print
) -> Path | None:
    """The run behind its uncertainty monitor on `options.deploy_scenario`; returns the recording's path."""
    from flightuq.workflows.deploy import DeployOptions, deploy

    say(
        f"\n[4/4] deploying behind the uncertainty monitor on {options.deploy_scenario}, where it did not train\n"
    )
    deployment = deploy(
        DeployOptions(
            run=run,
            scenario=options.deploy_scenario,
            episodes=options.deploy_episodes,
            contingency=options.deploy_contingency,
            seed=options.seed,
            out=folder / "deploy",
            recording=options.recording,
        ),
        say,
    )
    say(f"Figure 2: {deployment.figure}")
    return deployment.recording
