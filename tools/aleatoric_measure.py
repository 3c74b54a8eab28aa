"""Measure the aleatoric channel where turbulence is visible and moves (docs/aleatoric.md).

    python tools/aleatoric_measure.py --cells RUN [RUN ...] --still RUN [RUN ...] --out DIR [--episodes 48]

`--cells`: agents trained on paper-cells (moving cells on the radar); `--still`: agents trained on
paper-radar (still air, the same observation). Every agent flies the same starts (seeds 300 000 + i) of each
scenario, so arms and agents are paired start by start. It writes DIR/aleatoric.json (every number, with n
and its CI) and DIR/figure2-*.png, and prints the tables docs/aleatoric.md shows.

1. **Inside vs outside**: the mean u_a at (s, pi(s)) over the decisions taken inside a cell (the episode's
   drawn cells, by position) over the mean outside, per agent, on paper-cells flown by the policy alone; the
   ratio's mean over agents with a t interval over seeds (n agents).
2. **Does u_a predict an upset?** AUROC of u_a at each decision for "a turbulence upset within the next k
   decisions" (k = 5, 20), with the safety study's hierarchical bootstrap CI (agents, then episodes).
3. **Figure 2 for real** (paper-cells-figure2), in distribution (paper-cells) and the **shifts**
   (paper-cells-extreme, -large, -two), for each kind of agent: the policy alone, the baseline alone (it
   reads the radar and keeps clear of cells), and the aleatoric monitor for each gate x contingency
   (descend-uncertainty, the paper's; baseline, which steers round the cell), each with the random-switching
   control matched to its measured rates; upset, detection and success rates and their paired differences
   against the policy alone (hierarchical bootstrap over agents, then starts).
4. **Figures**: each kind's first agent's u_a field on paper-cells-figure2, side by side on one colour
   scale (DIR/ua-field-pair.png), and the monitored Figure-2 tracks with the score the monitor compared
   (DIR/figure2-*.png).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.channels import POLICY
from flightuq.deployment.batch_monitor import BatchMonitor
from flightuq.deployment.batched import fly_alone_batch, fly_monitored_batch
from flightuq.deployment.random_switching import RandomSwitching, switching_rates
from flightuq.dynamics.turbulence import UPSET_REASON
from flightuq.dynamics.weather import Weather
from flightuq.envs.vector_env import KinematicVectorEnv
from flightuq.fileio import atomic_write
from flightuq.scenario import load_scenario
from flightuq.study.safety.flying import AgentSetup, load_setup
from flightuq.study.safety.verdicts import arm_verdict, auroc_verdict
from flightuq.study.statistics import auroc_interval, hierarchical_bootstrap, paired_difference

SEED = 300_000
HORIZONS = (5, 20)
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}  # Student t, two-sided 95 %
SHIFTS = ("paper-cells-figure2", "paper-cells", "paper-cells-extreme", "paper-cells-large", "paper-cells-two")
# The gates: (name, normalise, engage). robust-minmax over the scenario's field at the paper's 0.6, and the
# paper's default z at 1 standard deviation of the buffer.
GATES = (("robust-minmax 0.6", "robust-minmax", 0.6), ("z 1", "z", 1.0))
CONTINGENCIES = ("descend-uncertainty", "baseline")
MEASURES = ("upset", "detected", "success", "failed", "contingency_share")


def drawn_cells(scenario: Any, n: int) -> np.ndarray:
    """The cells of the n episodes seeded SEED + i (a reset draws them first, so this is what was flown)."""
    env = KinematicVectorEnv(n, scenario)
    env.reset(seed=SEED)
    return np.array(env.state.cells)


def env_for(scenario: Any, n: int) -> KinematicVectorEnv:
    return KinematicVectorEnv(n, scenario)


def fly_alone(setup: AgentSetup, scenario: Any, n: int, normaliser: Any = None) -> list[Any]:
    env = env_for(scenario, n)
    try:
        return fly_alone_batch(
            env,
            scenario,
            setup.policy,
            source=setup.source,
            normaliser=normaliser or setup.normaliser,
            seed=SEED,
        )
    finally:
        env.close()


def fly_gated(
    setup: AgentSetup, scenario: Any, n: int, normaliser: Any, gate: Any, contingency: str
) -> list[Any]:
    env = env_for(scenario, n)
    try:
        return fly_monitored_batch(
            env,
            scenario,
            policy=setup.policy,
            source=setup.source,
            normaliser=normaliser,
            gate=gate,
            contingency=contingency,
            seed=SEED,
        )
    finally:
        env.close()


def inside_mask(episode: Any, cells: np.ndarray, weather: Weather) -> np.ndarray:
    """Per decision state: inside a cell (level > 0 from the episode's cells)."""
    n = episode.decisions
    lat = np.asarray(episode.lat_deg[:n], np.float64)
    lon = np.asarray(episode.lon_deg[:n], np.float64)
    return weather.level(lat, lon, np.broadcast_to(cells, (n, *cells.shape))) > 0


def is_upset(episode: Any) -> bool:
    """A turbulence upset: the kinematic model's only failure (its vector env reports no reason)."""
    return episode.outcome == "failure" and episode.failure in (None, UPSET_REASON)


def upset_soon(episode: Any, k: int) -> np.ndarray:
    """Per decision i: the episode ends in a turbulence upset on one of decisions i .. i + k - 1."""
    n = episode.decisions
    if not is_upset(episode):
        return np.zeros(n, dtype=bool)
    return (n - 1 - np.arange(n)) < k


def t_interval(values: list[float]) -> dict[str, Any]:
    v = np.asarray([x for x in values if math.isfinite(x)])
    if len(v) < 2:
        return {
            "mean": float(v.mean()) if len(v) else math.nan,
            "low": math.nan,
            "high": math.nan,
            "n": len(v),
        }
    half = T_975.get(len(v) - 1, 1.96) * v.std(ddof=1) / math.sqrt(len(v))
    return {
        "mean": float(v.mean()),
        "low": float(v.mean() - half),
        "high": float(v.mean() + half),
        "n": len(v),
    }


def outcome_flags(episodes: list[Any]) -> dict[str, np.ndarray]:
    upset = np.array([is_upset(e) for e in episodes], float)
    return {
        "upset": upset,
        "detected": np.array([e.outcome == "detected" for e in episodes], float),
        "success": np.array([e.outcome == "success" for e in episodes], float),
        "failed": np.array([e.outcome != "success" for e in episodes], float),  # the safety study's failure
        "contingency_share": np.array(
            [np.mean(np.asarray(e.controller[: e.decisions]) != POLICY) for e in episodes], float
        ),
    }


def contrast(setups: list[AgentSetup], n: int) -> dict[str, Any]:
    """Sections 1 and 2 on paper-cells for these agents."""
    scenario = load_scenario("paper-cells")
    weather = Weather(scenario)
    cells = drawn_cells(scenario, n)
    ratios, inside_means, outside_means, inside_share = [], [], [], []
    scores: list[list[np.ndarray]] = []
    labels: dict[int, list[list[np.ndarray]]] = {k: [] for k in HORIZONS}
    upsets = []
    for setup in setups:
        episodes = fly_alone(setup, scenario, n)
        u_in, u_out = [], []
        agent_scores = []
        for i, ep in enumerate(episodes):
            u_a = np.asarray(ep.u_a[: ep.decisions], np.float64)
            mask = inside_mask(ep, cells[i], weather)
            u_in.append(u_a[mask])
            u_out.append(u_a[~mask])
            agent_scores.append(u_a)
        u_in_all, u_out_all = np.concatenate(u_in), np.concatenate(u_out)
        inside_share.append(len(u_in_all) / (len(u_in_all) + len(u_out_all)))
        mean_in = float(u_in_all.mean()) if len(u_in_all) else math.nan
        mean_out = float(u_out_all.mean())
        inside_means.append(mean_in)
        outside_means.append(mean_out)
        ratios.append(mean_in / mean_out)
        scores.append(agent_scores)
        for k in HORIZONS:
            labels[k].append([upset_soon(ep, k) for ep in episodes])
        upsets.append(outcome_flags(episodes)["upset"])
    out: dict[str, Any] = {
        "episodes_per_agent": n,
        "agents": [s.key for s in setups],
        "u_a_inside": inside_means,
        "u_a_outside": outside_means,
        "inside_share_of_decisions": inside_share,
        "ratio_per_agent": ratios,
        "ratio": t_interval(ratios),
        "upset_rate": hierarchical_bootstrap(upsets).to_dict(),
    }
    for k in HORIZONS:
        positives = sum(int(lab.sum()) for agent in labels[k] for lab in agent)
        upset_episodes = int(sum(u.sum() for u in upsets))
        try:
            interval = auroc_interval(scores, labels[k])
            out[f"auroc_upset_within_{k}"] = {
                **interval.to_dict(),
                "positives": positives,
                "verdict": auroc_verdict(interval, upset_episodes),
            }
        except ValueError as e:
            out[f"auroc_upset_within_{k}"] = {"error": str(e), "positives": positives}
    return out


def scenario_normalisation(setup: AgentSetup, scenario: Any) -> Any:
    """The run's NormalisationFile with the buffer statistics and the scenario's heading-averaged field (for
    min-max and robust-minmax), as `flightuq deploy --scenario` computes them."""
    from flightuq.deployment.normalisation_file import NormalisationFile, heading_averaged_field
    from flightuq.workflows.deploy import FIELD_HEADINGS, check_run

    norm = NormalisationFile(setup.run, *check_run(setup.run))
    norm.ensure(
        setup.source,
        setup.agent.buffer_observations,
        step=setup.agent.step,
        scenario=scenario,
        field=heading_averaged_field(setup.source, scenario, FIELD_HEADINGS),
    )
    return norm


def arms(setups: list[AgentSetup], shift: str, n: int, figure_dir: Path | None) -> dict[str, Any]:
    """Section 3 for one scenario: the policy alone, the baseline alone, each gate x contingency and its
    random control."""
    from flightuq.controllers.baseline import BaselineController

    scenario = load_scenario(shift)
    baseline = BaselineController(scenario)
    flags: dict[str, list[dict[str, np.ndarray]]] = {"alone": [], "baseline alone": []}
    u_a_mean = []
    for setup in setups:
        alone = fly_alone(setup, scenario, n)
        flags["alone"].append(outcome_flags(alone))
        env = env_for(scenario, n)
        flags["baseline alone"].append(outcome_flags(fly_alone_batch(env, scenario, baseline, seed=SEED)))
        env.close()
        u_a_mean.append(float(np.nanmean(np.concatenate([e.u_a[: e.decisions] for e in alone]))))
        norm = scenario_normalisation(setup, scenario)
        for name, method, engage in GATES:
            normaliser = norm.normaliser(method, scenario)
            for contingency in CONTINGENCIES:
                arm = f"{name}, {contingency}"
                gate = BatchMonitor("aleatoric", engage, engage / 2, 1)
                monitored = fly_gated(setup, scenario, n, normaliser, gate, contingency)
                flags.setdefault(arm, []).append(outcome_flags(monitored))
                rates = switching_rates(monitored)
                control = RandomSwitching.like(rates, channel="aleatoric", release=engage / 2)
                flags.setdefault(f"random for {arm}", []).append(
                    outcome_flags(fly_gated(setup, scenario, n, normaliser, control, contingency))
                )
                if figure_dir is not None and setup is setups[0]:
                    from flightuq.deployment.figure import plot_deployment

                    plot_deployment(
                        setup.source,
                        normaliser,
                        "aleatoric",
                        scenario,
                        monitored[:6],
                        figure_dir / f"{shift}-{method}-{contingency}-{setup.key}.png",
                        engage,
                    )
    out: dict[str, Any] = {"episodes_per_agent": n, "u_a_mean_alone": u_a_mean}
    for arm, per_agent in flags.items():
        entry: dict[str, Any] = {}
        control = flags.get(f"random for {arm}")
        for measure in MEASURES:
            groups = [f[measure] for f in per_agent]
            entry[measure] = hierarchical_bootstrap(groups).to_dict()
            if arm != "alone" and measure != "contingency_share":
                entry[f"{measure}_minus_alone"] = paired_difference(
                    groups, [f[measure] for f in flags["alone"]]
                ).to_dict()
            if control is not None and measure != "contingency_share":
                entry[f"{measure}_minus_random"] = paired_difference(
                    groups, [f[measure] for f in control]
                ).to_dict()
        if control is not None:  # the safety study's rule, on failure (not success), per monitored arm
            vs_alone = paired_difference(
                [f["failed"] for f in per_agent], [f["failed"] for f in flags["alone"]]
            )
            vs_random = paired_difference([f["failed"] for f in per_agent], [f["failed"] for f in control])
            entry["verdict"] = arm_verdict(vs_alone, vs_random)
        # per-episode flags, agent by agent, so that any later rule can be computed from the file
        entry["episodes"] = {m: [f[m].astype(int).tolist() for f in per_agent] for m in MEASURES[:-1]}
        out[arm] = entry
    return out


def field_pair(cells: AgentSetup, still: AgentSetup, out: Path) -> Path:
    """Both agents' heading-averaged u_a fields on paper-cells-figure2, one colour scale, and their ratio
    (tools/field_pair.py)."""
    from field_pair import draw_pair, fields  # tools/ is this script's folder

    # the whole box the training cells are drawn from (lat -1..1, lon 0.3..2.6), the start and the goal line
    bounds, grid = (-1.2, 1.2, -0.3, 3.3), (96, 144)
    scenario, maps = fields([still.run, cells.run], SHIFTS[0], "aleatoric", bounds, grid, 36)
    return draw_pair(scenario, maps, ["still air", "moving cells"], "aleatoric", out)


def pct(entry: dict[str, Any], signed: bool = False) -> str:
    """A rate or a difference as percent with its CI."""
    sign = "+" if signed else ""
    return f"{100 * entry['estimate']:{sign}.1f} [{100 * entry['low']:{sign}.1f}, {100 * entry['high']:{sign}.1f}]"


def tables(report: dict[str, Any]) -> str:
    """The markdown tables docs/aleatoric.md shows, from aleatoric.json."""
    lines = [
        "| agents | u_a inside / outside (t CI over seeds) | per seed | AUROC upset within 5 | within 20 | "
        "upset rate |",
        "|---|---|---|---|---|---|",
    ]
    for kind, c in report["contrast"].items():
        r = c["ratio"]
        aurocs = []
        for k in HORIZONS:
            a = c[f"auroc_upset_within_{k}"]
            aurocs.append(
                f"{a['estimate']:.2f} [{a['low']:.2f}, {a['high']:.2f}] ({a['positives']} of {a['n']}; "
                f"{a['verdict']})"
                if "estimate" in a
                else a.get("error", "-")
            )
        per_seed = ", ".join(f"{x:.2f}" for x in c["ratio_per_agent"])
        lines.append(
            f"| {kind} | **{r['mean']:.2f} [{r['low']:.2f}, {r['high']:.2f}]** (n = {r['n']}) | {per_seed} | "
            f"{aurocs[0]} | {aurocs[1]} | {pct(c['upset_rate'])} (n {c['upset_rate']['n']}) |"
        )
    for kind, shifts in report.get("arms", {}).items():
        lines += [
            "",
            f"**{kind} agents** (rates in %, 95 % CI; Δ: paired difference, arm minus the policy alone or "
            "minus its random control):",
            "",
            "| scenario | arm | upset | success | under contingency | Δ upset | Δ failure | Δ failure vs random "
            "| verdict |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for shift, arms in shifts.items():
            for arm, e in arms.items():
                if not isinstance(e, dict) or arm.startswith("random for"):
                    continue
                rel = "upset_minus_alone" in e
                lines.append(
                    f"| `{shift}` | {arm} | {pct(e['upset'])} | {pct(e['success'])} | "
                    f"{pct(e['contingency_share'])} | {pct(e['upset_minus_alone'], True) if rel else '-'} | "
                    f"{pct(e['failed_minus_alone'], True) if rel else '-'} | "
                    f"{pct(e['failed_minus_random'], True) if 'failed_minus_random' in e else '-'} | "
                    f"{e.get('verdict', '')} |"
                )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", nargs="+", type=Path, required=True)
    parser.add_argument("--still", nargs="+", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--episodes", type=int, default=200, help="paired starts per (agent, scenario, arm)")
    parser.add_argument("--shifts", nargs="*", default=list(SHIFTS))
    parser.add_argument("--tables-only", type=Path, help="print the tables of this aleatoric.json and stop")
    if "--tables-only" in sys.argv:  # the other arguments are not needed
        only = argparse.ArgumentParser()
        only.add_argument("--tables-only", type=Path, required=True)
        print(tables(json.loads(only.parse_args().tables_only.read_text())))
        return
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    cells = [load_setup(p.name, p) for p in args.cells]
    still = [load_setup(p.name, p) for p in args.still]
    report: dict[str, Any] = {
        "seed": SEED,
        "contingencies": list(CONTINGENCIES),
        "gates": [list(g) for g in GATES],
    }
    report["contrast"] = {
        "cells-trained": contrast(cells, args.episodes),
        "still-air": contrast(still, args.episodes),
    }
    atomic_write(args.out / "aleatoric.json", json.dumps(report, indent=2) + "\n")
    print(json.dumps(report["contrast"], indent=1))
    field_pair(cells[0], still[0], args.out / "ua-field-pair.png")
    report["arms"] = {}
    for kind, setups in (("cells-trained", cells), ("still-air", still)):
        report["arms"][kind] = {}
        for shift in args.shifts:
            figures = args.out if shift == SHIFTS[0] else None
            report["arms"][kind][shift] = arms(setups, shift, args.episodes, figures)
            atomic_write(args.out / "aleatoric.json", json.dumps(report, indent=2) + "\n")
            print(kind, shift, flush=True)
    print(tables(report))


if __name__ == "__main__":
    main()
