"""Cost of the deployment monitor per decision against the bare policy decision, measured in one run.

Times, per decision, on observations from the run's replay buffer (1 torch thread, float32 critics):
  * bare: the policy's decision alone (`AgentController.act`, what `flightuq fly` pays);
  * monitored, policy flying: the monitor's (u_e, u_a) at (s, pi(s)), its scores and state machine, and
    the policy's action (the actor pass is shared);
  * monitored, each contingency flying (its own query included): descend-uncertainty (4 x 8 rows, one
    forward), confident-action (9 candidates, one critic forward) and its fallback;
and prints each as microseconds and as overhead over bare, against the budget of 1 ms. It also
times the parts (scoring one row with float32 vs bfloat16 hidden matmuls, locating the aircraft) and
checks descend-uncertainty's central-difference direction against the autograd gradient chained through
the observation's Jacobian (angle between the two, and the autograd route's cost).

    nice .venv/bin/python tools/bench_monitor.py runs/agent40k
    nice .venv/bin/python tools/bench_monitor.py runs/agent40k --decisions 400 --repeats 7
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a run folder of `flightuq train` (model.safetensors, buffer.npz)")
    p.add_argument("--decisions", type=int, default=300, help="observations per timing pass")
    p.add_argument("--repeats", type=int, default=5, help="timing passes (the best is kept)")
    args = p.parse_args()

    from flightuq.agent.train import configure_runtime
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.deployment import Monitor, SwitchingController, monitored_controller
    from flightuq.deployment.contingencies import ConfidentAction, DescendUncertainty
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.position import Locator
    from flightuq.deployment.sources import AgentSource
    from flightuq.workflows.common import run_scenario

    configure_runtime(1)
    agent = load_agent(args.run)
    scenario = run_scenario(agent, None)
    rng = np.random.default_rng(0)
    buffer_obs = agent.buffer_observations()
    rows = buffer_obs[rng.choice(len(buffer_obs), args.decisions, replace=False)]
    bf16 = agent.agent.critic.hidden_matmul_dtype
    one = torch.from_numpy(rows[:1])
    with torch.no_grad():
        critic_bf16 = best_us(
            lambda _: agent.agent.critic(one, agent.agent.actor.act(one)), rows[:50], args.repeats
        )
    source = AgentSource(agent)  # float32 from here on
    with torch.no_grad():
        critic_fp32 = best_us(
            lambda _: agent.agent.critic(one, agent.agent.actor.act(one)), rows[:50], args.repeats
        )
    norm_file = NormalisationFile(args.run, args.run / "model.safetensors", args.run / "buffer.npz")
    norm_file.ensure(source, agent.buffer_observations, step=agent.step)
    normaliser = norm_file.normaliser("z")

    def monitor_with(contingency) -> SwitchingController:
        # engage below any score: the contingency flies every decision (release never reached).
        return SwitchingController(policy, contingency, source, normaliser, Monitor("both", -1e9, -1e9))

    policy = AgentController(agent)
    calm = monitored_controller(scenario, source, normaliser, policy=policy, channel="both", engage=1e9)
    descend = DescendUncertainty(scenario, source, normaliser, "both")
    strict = Monitor("both", -1e9, -1e9)  # no candidate is under release: always the fallback
    confident = ConfidentAction(source.candidates, normaliser, Monitor("both", 1e9, 1e9), descend)
    fallback = ConfidentAction(source.candidates, normaliser, strict, descend)
    bare = best_us(policy.act, rows, args.repeats)

    def engaging(contingency) -> Callable[[np.ndarray], object]:
        # every decision is the one where the monitor engages: no rows were fetched in its batch
        controller = monitor_with(contingency)

        def decide(row: np.ndarray) -> object:
            controller.monitor.reset()
            return controller.act(row)

        return decide

    timed = {
        "monitored, policy flying": best_us(calm.act, rows, args.repeats),
        "monitored, descend-uncertainty flying": best_us(monitor_with(descend).act, rows, args.repeats),
        "monitored, confident-action flying": best_us(monitor_with(confident).act, rows, args.repeats),
        "monitored, confident-action -> fallback": best_us(monitor_with(fallback).act, rows, args.repeats),
        "engage decision, descend-uncertainty": best_us(engaging(descend), rows, args.repeats),
        "engage decision, confident-action -> fallback": best_us(engaging(fallback), rows, args.repeats),
    }
    print(
        f"run {args.run} (step {agent.step}), scenario {scenario.name}, {args.decisions} decisions x best of {args.repeats}"
    )
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread; CPU time per decision\n")
    print(f"| decision | us | overhead over bare | overhead / bare | within {BUDGET_US:.0f} us |")
    print("|:--|--:|--:|--:|:--|")
    print(f"| bare policy | {bare:.0f} | - | - | - |")
    for name, us in timed.items():
        over = us - bare
        print(
            f"| {name} | {us:.0f} | {over:.0f} | {over / bare:.2f}x | {'yes' if over <= BUDGET_US else 'NO'} |"
        )

    locate = Locator(scenario)
    print("\nparts:")
    print(
        f"  critic + actor, one row: bfloat16 hidden {critic_bf16:.0f} us, float32 {critic_fp32:.0f} us "
        f"({critic_bf16 / critic_fp32:.1f}x; trained with {bf16})"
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
