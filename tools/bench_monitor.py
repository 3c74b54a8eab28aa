"""Cost of the deployment monitor per decision against the bare policy decision, before/after, in one run.

Times, per decision, on observations from the run's replay buffer (1 torch thread, float32 critics), in the
package at --baseline (default: the last commit before the one inference object) and in the working tree,
each in its own process, the two at the same time (the best of --sides runs each):
  * bare: the policy's decision alone (`AgentController.act`, what `flightuq fly` pays);
  * monitored, policy flying: the monitor's (u_e, u_a) at (s, pi(s)), its scores and state machine, and
    the policy's action (the actor pass is shared);
  * monitored, each contingency flying (its own query included): descend-uncertainty (4 x 8 rows, one
    forward), confident-action (9 candidates, one critic forward) and its fallback;
  * the monitor's source on one row and on a batch of 64 aircraft, the policy's actions with (u_e, u_a) at
    them for those 64 (one forward after, two calls before), and confident-action's 9 candidates;
and prints each as microseconds, before / after, and as overhead over bare against a budget of 1 ms. It
also times the parts (scoring one row with float32 vs bfloat16 hidden matmuls, locating the aircraft) and
checks descend-uncertainty's central-difference direction against the autograd gradient chained through
the observation's Jacobian (angle between the two, and the autograd route's cost), on the working tree.
Without RUN a run with the default networks (N = 5, 256x256; not trained: the cost is the same) is written
into a temporary folder first.

    nice .venv/bin/python tools/bench_monitor.py runs/agent40k
    nice .venv/bin/python tools/bench_monitor.py --decisions 400 --repeats 7
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
from baseline import BEFORE, ROOT, baseline_package, run_sides

BUDGET_US = 1000.0


def best_us(fn: Callable[[np.ndarray], object], rows: np.ndarray, repeats: int) -> float:
    """Best over `repeats` passes of the mean CPU time of fn(row) over rows, in microseconds. CPU time
    (`process_time`, one thread) rather than wall time: on a shared machine wall time counts the others."""
    fn(rows[0])
    best = math.inf
    for _ in range(repeats):
        t0 = time.process_time()
        for row in rows:
            fn(row)
        best = min(best, (time.process_time() - t0) / len(rows))
    return best * 1e6


def autograd_direction(
    agent, scenario, lat: float, lon: float, channel: str, step_m: float
) -> tuple[float, float]:
    """d(heading-mean u)/d(north, east) as du/dobs (autograd through actor and critics) times dobs/dpos
    (central differences of the numpy observation, which has no network in it)."""
    from flightuq.geodesy import forward
    from flightuq.task.observation import Observer

    observer = Observer(scenario)
    headings = np.linspace(-180.0, 180.0, 8, endpoint=False)
    obs = observer.observe(np.full(8, lat), np.full(8, lon), headings)
    _, grad = agent.uncertainty_gradient(obs, channel)
    out = []
    for az in (0.0, 90.0):
        plus = forward(lat, lon, az, step_m)[:2]
        minus = forward(lat, lon, az + 180.0, step_m)[:2]
        jac = (
            observer.observe(plus[0], plus[1], headings) - observer.observe(minus[0], minus[1], headings)
        ) / (2 * step_m)
        out.append(float(np.mean(np.sum(grad * jac, axis=1))))
    return out[0], out[1]


def decision_costs(run: Path, decisions: int, repeats: int) -> dict[str, float]:
    """Microseconds per decision of the bare policy and of each monitored case, on this process's package
    (the same public calls on either side: `AgentSource`, `AgentController`, the contingencies)."""
    from flightuq.agent.train import configure_runtime
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.deployment import Monitor, SwitchingController, monitored_controller
    from flightuq.deployment.contingencies import ConfidentAction, DescendUncertainty
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.sources import AgentSource
    from flightuq.workflows.common import run_scenario

    configure_runtime(1)
    agent = load_agent(run)
    scenario = run_scenario(agent, None)
    rng = np.random.default_rng(0)
    buffer_obs = agent.buffer_observations()
    rows = buffer_obs[rng.choice(len(buffer_obs), decisions, replace=False)]
    source = AgentSource(agent)
    norm_file = NormalisationFile(run, run / "model.safetensors", run / "buffer.npz")
    norm_file.ensure(source, agent.buffer_observations, step=agent.step)
    normaliser = norm_file.normaliser("z")
    policy = AgentController(agent)

    def monitor_with(contingency) -> SwitchingController:
        # engage below any score: the contingency flies every decision (release never reached).
        return SwitchingController(policy, contingency, source, normaliser, Monitor("both", -1e9, -1e9))

    def engaging(contingency) -> Callable[[np.ndarray], object]:
        # every decision is the one where the monitor engages: no rows were fetched in its batch
        controller = monitor_with(contingency)

        def decide(row: np.ndarray) -> object:
            controller.monitor.reset()
            return controller.act(row)

        return decide

    calm = monitored_controller(scenario, source, normaliser, policy=policy, channel="both", engage=1e9)
    descend = DescendUncertainty(scenario, source, normaliser, "both")
    strict = Monitor("both", -1e9, -1e9)  # no candidate is under release: always the fallback
    confident = ConfidentAction(source.candidates, normaliser, Monitor("both", 1e9, 1e9), descend)
    fallback = ConfidentAction(source.candidates, normaliser, strict, descend)
    fleet = rows[:64]
    candidate_actions = np.linspace(-1.0, 1.0, 9, dtype=np.float32)[:, None]
    return {
        "bare policy": best_us(policy.act, rows, repeats),
        "monitored, policy flying": best_us(calm.act, rows, repeats),
        "monitored, descend-uncertainty flying": best_us(monitor_with(descend).act, rows, repeats),
        "monitored, confident-action flying": best_us(monitor_with(confident).act, rows, repeats),
        "monitored, confident-action -> fallback": best_us(monitor_with(fallback).act, rows, repeats),
        "engage decision, descend-uncertainty": best_us(engaging(descend), rows, repeats),
        "engage decision, confident-action -> fallback": best_us(engaging(fallback), rows, repeats),
        "source, one row": best_us(lambda r: source(r[None]), rows, repeats),
        "source, 64 aircraft in one batch (per call)": best_us(lambda _: source(fleet), rows[:50], repeats),
        "64 aircraft: actions and (u_e, u_a) (per call)": best_us(
            lambda _: fleet_decision(policy, source, fleet), rows[:50], repeats
        ),
        "candidates, 9 actions": best_us(
            lambda r: source.candidates(np.repeat(r[None], 9, axis=0), candidate_actions), rows, repeats
        ),
    }


def fleet_decision(policy, source, fleet: np.ndarray) -> object:
    """The policy's actions and the monitor's (u_e, u_a) at them for a batch of aircraft: one forward where
    the source offers it (`policy_and_uncertainty`), else the actor and the source apart."""
    if hasattr(source, "policy_and_uncertainty"):
        return source.policy_and_uncertainty(fleet)
    return policy.act(fleet), source(fleet)


def untrained_run(folder: Path) -> Path:
    """A run with the default networks and a buffer, written without any update (seconds)."""
    run = folder / "run"
    train = ["train", "--steps", "1200", "--learning-starts", "1200", "--no-progress", "--out", str(run)]
    subprocess.run([sys.executable, "-m", "flightuq.cli", *train], check=True, capture_output=True)
    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, nargs="?", help="a `flightuq train` run folder (default: write one)")
    p.add_argument("--decisions", type=int, default=300, help="observations per timing pass")
    p.add_argument("--repeats", type=int, default=5, help="timing passes (the best is kept)")
    p.add_argument(
        "--baseline", default=BEFORE, help=f"git revision of the before side, or none (default {BEFORE})"
    )
    p.add_argument("--sides", type=int, default=2, help="runs of both sides for before/after (best kept)")
    p.add_argument("--side", choices=("before", "after"), help=argparse.SUPPRESS)  # one side's decision costs
    args = p.parse_args()
    if args.side is not None:
        print(json.dumps(decision_costs(args.run, args.decisions, args.repeats)))
        return
    with tempfile.TemporaryDirectory(prefix="bench-monitor-") as tmp:
        run = args.run.resolve() if args.run else untrained_run(Path(tmp))
        report(run, args)


def report(run: Path, args: argparse.Namespace) -> None:
    argv = [str(Path(__file__).resolve()), str(run)]
    argv += ["--decisions", str(args.decisions), "--repeats", str(args.repeats)]
    best: dict[str, dict[str, float]] = {}
    package = nullcontext(None) if args.baseline == "none" else baseline_package(args.baseline)
    with package as before_root:
        sides = {"after": ROOT} if before_root is None else {"before": before_root, "after": ROOT}
        for _ in range(args.sides):
            for side, costs in run_sides(sides, argv).items():
                for name, us in costs.items():
                    best.setdefault(side, {})
                    best[side][name] = min(best[side].get(name, math.inf), us)
    print(
        f"run {run}, {args.decisions} decisions x best of {args.repeats}, best of {args.sides} processes a side"
    )
    print(f"torch {torch.__version__}, 1 thread; CPU time per decision; before = {args.baseline}\n")
    after = best["after"]
    bare = after["bare policy"]
    if "before" in best:
        print(
            f"| decision | before us | after us | before / after | overhead over bare | within {BUDGET_US:.0f} us |"
        )
        print("|:--|--:|--:|--:|--:|:--|")
    else:
        print(f"| decision | us | overhead over bare | within {BUDGET_US:.0f} us |\n|:--|--:|--:|:--|")
    for name, us in after.items():
        monitored = name.startswith(("monitored", "engage"))
        over = f"{us - bare:.0f}" if monitored else "-"
        within = ("yes" if us - bare <= BUDGET_US else "NO") if monitored else "-"
        if "before" in best:
            was = best["before"][name]
            print(f"| {name} | {was:.0f} | {us:.0f} | {was / us:.2f}x | {over} | {within} |")
        else:
            print(f"| {name} | {us:.0f} | {over} | {within} |")
    parts(run, args)


def parts(run: Path, args: argparse.Namespace) -> None:
    """The working tree's parts: one row's critics in both matmul types, locating, scoring, and the
    descent direction by central differences against autograd."""
    from flightuq.agent.train import configure_runtime
    from flightuq.agent.trained import load_agent
    from flightuq.deployment.contingencies import DescendUncertainty
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.position import Locator
    from flightuq.deployment.sources import AgentSource
    from flightuq.workflows.common import run_scenario

    configure_runtime(1)
    agent = load_agent(run)
    scenario = run_scenario(agent, None)
    rng = np.random.default_rng(0)
    buffer_obs = agent.buffer_observations()
    rows = buffer_obs[rng.choice(len(buffer_obs), args.decisions, replace=False)]
    bf16 = agent.agent.critic.hidden_matmul_dtype
    one = torch.from_numpy(rows[:1])
    with torch.no_grad():
        critic_run = best_us(
            lambda _: agent.agent.critic(one, agent.agent.actor.act(one)), rows[:50], args.repeats
        )
        agent.agent.critic.hidden_matmul_dtype = None
        critic_fp32 = best_us(
            lambda _: agent.agent.critic(one, agent.agent.actor.act(one)), rows[:50], args.repeats
        )
        agent.agent.critic.hidden_matmul_dtype = bf16
    source = AgentSource(agent)
    norm_file = NormalisationFile(run, run / "model.safetensors", run / "buffer.npz")
    norm_file.ensure(source, agent.buffer_observations, step=agent.step)
    normaliser = norm_file.normaliser("z")
    descend = DescendUncertainty(scenario, source, normaliser, "both")
    locate = Locator(scenario)
    print("\nparts (working tree):")
    print(
        f"  module forward, critic + actor, one row: the run's matmul type ({bf16}) {critic_run:.0f} us, "
        f"float32 {critic_fp32:.0f} us ({critic_run / critic_fp32:.1f}x)"
    )
    print(f"  locate from the observation: {best_us(locate, rows, args.repeats):.1f} us")
    print(
        f"  scores of one decision: {best_us(lambda r: normaliser.score(0.1, 3.0), rows, args.repeats):.1f} us"
    )

    # Central differences vs autograd: direction agreement where the field has a slope worth following.
    angles, cd_us, ag_us = [], [], []
    for row in rows[:40]:
        lat, lon, _ = locate(row)
        t0 = time.process_time()
        cd = descend.descent_azimuth(lat, lon)
        cd_us.append(time.process_time() - t0)
        t0 = time.process_time()
        g_n, g_e = autograd_direction(agent, scenario, lat, lon, descend.last_channel, descend.step_m)
        ag_us.append(time.process_time() - t0)
        if cd is not None and (g_n or g_e):
            ag = math.degrees(math.atan2(-g_e, -g_n))
            angles.append(abs((cd - ag + 180.0) % 360.0 - 180.0))
    print(
        f"  descent direction, central differences ({descend.step_m:.0f} m) vs autograd x observation "
        f"Jacobian over {len(angles)} buffer positions: median angle {np.median(angles):.1f} deg, "
        f"90th percentile {np.percentile(angles, 90):.1f} deg; cost {np.median(cd_us) * 1e6:.0f} us vs "
        f"{np.median(ag_us) * 1e6:.0f} us"
    )


if __name__ == "__main__":
    main()
