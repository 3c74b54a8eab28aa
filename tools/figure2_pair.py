"""The paper's Figure 2 as a measured pair: one start flown by the policy alone (turbulence upset) and by the
same policy behind the aleatoric monitor (the contingency routes round the cell, control returns, the goal
is reached), with the episode's own drawn cell, and beside it the score the monitor compared.

    python tools/figure2_pair.py RUN [--scenario paper-cells] [--starts 200] [--seed 300000]
        [--normalise z] [--threshold 1] [--contingency baseline] --out figure2-pair.png

Flies the starts seed .. seed + starts - 1 both ways (the aleatoric measurement's starts and gate,
tools/aleatoric_measure.py), prints how many pairs went upset -> success, success -> upset and so on, and
draws the first upset -> success pair in which the contingency flew (or says there is none).
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--scenario", default="paper-cells")
    parser.add_argument("--starts", type=int, default=200)
    parser.add_argument("--seed", type=int, default=300_000)
    parser.add_argument("--normalise", default="z")
    parser.add_argument("--threshold", type=float, default=1.0)
    parser.add_argument("--contingency", default="baseline")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    import torch
    from aleatoric_measure import scenario_normalisation  # tools/ is this script's folder

    from flightuq.channels import POLICY
    from flightuq.deployment.batch_monitor import BatchMonitor
    from flightuq.deployment.batched import fly_alone_batch, fly_monitored_batch
    from flightuq.envs.vector_env import KinematicVectorEnv
    from flightuq.scenario import load_scenario
    from flightuq.study.safety.flying import load_setup

    torch.set_num_threads(1)
    scenario = load_scenario(args.scenario)
    setup = load_setup(args.run.name, args.run)
    normaliser = scenario_normalisation(setup, scenario).normaliser(args.normalise, scenario)
    env = KinematicVectorEnv(args.starts, scenario)
    env.reset(seed=args.seed)
    cells = np.array(env.state.cells)  # each start's drawn cells (a reset draws them first)
    alone = fly_alone_batch(
        env, scenario, setup.policy, source=setup.source, normaliser=normaliser, seed=args.seed
    )
    gate = BatchMonitor("aleatoric", args.threshold, args.threshold / 2, 1)
    monitored = fly_monitored_batch(
        env,
        scenario,
        policy=setup.policy,
        source=setup.source,
        normaliser=normaliser,
        gate=gate,
        contingency=args.contingency,
        seed=args.seed,
    )
    env.close()
    pairs = collections.Counter((a.outcome, m.outcome) for a, m in zip(alone, monitored, strict=True))
    print(
        f"{args.starts} paired starts (alone -> monitored): "
        + ", ".join(f"{a} -> {m}: {n}" for (a, m), n in pairs.most_common())
    )
    chosen = next(
        (
            i
            for i, (a, m) in enumerate(zip(alone, monitored, strict=True))
            if a.outcome == "failure" and m.outcome == "success" and any(c != POLICY for c in m.controller)
        ),
        None,
    )
    if chosen is None:
        print("no start where the policy alone was upset and the monitored flight, handing over, succeeded")
        return
    print(f"drawing start {chosen} (seed {args.seed + chosen})")
    draw(scenario, alone[chosen], monitored[chosen], cells[chosen], args, normaliser.method)


def draw(scenario, alone, monitored, cells, args, method: str) -> None:  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from flightuq.channels import POLICY
    from flightuq.figures.heatmap import save_png
    from flightuq.figures.overlays import controller_color, draw_scenario, range_ring

    fig, (ax, ax_score) = plt.subplots(1, 2, figsize=(13, 5.2), layout="constrained")
    draw_scenario(ax, scenario)
    for lat, lon, radius, level in cells:
        if level > 0:
            ring_lat, ring_lon = range_ring(float(lat), float(lon), float(radius))
            ax.fill(ring_lon, ring_lat, color="tab:red", alpha=0.25, lw=0)
            ax.plot(
                ring_lon, ring_lat, color="tab:red", lw=1.2, label=f"this start's cell (level {int(level)})"
            )
    ax.plot(
        alone.lon_deg,
        alone.lat_deg,
        ":",
        color="black",
        lw=1.6,
        label=f"policy alone: {alone.outcome} (upset)",
    )
    ax.plot(alone.lon_deg[-1], alone.lat_deg[-1], "x", color="black", ms=9)
    points = np.column_stack([monitored.lon_deg, monitored.lat_deg])
    colours = [controller_color(str(c)) for c in monitored.controller[: len(points) - 1]]
    ax.add_collection(LineCollection(np.stack([points[:-1], points[1:]], axis=1), colors=colours, lw=2.2))
    ax.plot([], [], color=controller_color(POLICY), lw=2.2, label="monitored: policy")
    ax.plot(
        [],
        [],
        color=controller_color(args.contingency),
        lw=2.2,
        label=f"monitored: {args.contingency} ({monitored.outcome})",
    )
    ax.set_aspect(1.0 / np.cos(np.radians(float(np.mean(monitored.lat_deg)))))
    ax.set_xlabel("longitude (°)")
    ax.set_ylabel("latitude (°)")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("the same start, alone and behind the aleatoric monitor", fontsize=9)
    for episode, style, label in ((alone, ":", "policy alone"), (monitored, "-", "monitored")):
        flown = np.asarray(episode.u_a_norm[: episode.decisions], np.float64)
        ax_score.plot(
            np.arange(len(flown)), flown, style, color="black" if style == ":" else "tab:green", label=label
        )
    ax_score.axhline(args.threshold, color="red", ls="--", lw=1.2, label=f"threshold {args.threshold:g}")
    ax_score.axhline(args.threshold / 2, color="red", ls=":", lw=1.0, label=f"release {args.threshold / 2:g}")
    ax_score.set_xlabel("decision")
    ax_score.set_ylabel(f"aleatoric score at (s, pi(s)) ({method})")
    ax_score.set_title("what the monitor compared", fontsize=9)
    ax_score.legend(fontsize=7)
    fig.suptitle(
        f"Figure 2, measured: {args.run.name} on {scenario.name}, one of {args.starts} paired starts "
        f"(aleatoric, {method} {args.threshold:g}, {args.contingency})",
        fontsize=10,
    )
    print(f"wrote {save_png(fig, args.out)}")


if __name__ == "__main__":
    main()
