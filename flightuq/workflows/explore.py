"""The exploration study: run the sweep of a shipped study config (studies/exploration*.toml), then
measure every run, give the verdicts and write the figures and report.md; or (`report_only`) only the
latter from a finished study folder. Every number in the report is computed from the run folders here.

Study folder (default runs/explore-<scale>): the sweep's own files (sweep.toml, plan.json, runs/, summary.json)
and, beside them (or in --out with report_only):
    report.md   measures.json (every run's measures)   verdicts.json (cells, distances, overall)
    exploration-success.png   exploration-coverage.png   exploration-steps.png
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write, read_toml
from flightuq.workflows.options import EXPLORE_SCALES, ExploreOptions

if TYPE_CHECKING:  # the study's modules load numpy, matplotlib and the envs; the command line imports this
    from flightuq.study.exploration import RunMeasures, StudyVerdicts
    from flightuq.study.exploration_figures import CoverageMap

RANDOM_EPISODES = 200  # random-policy reach per rung in the report (tools/random_reach.py's default)
FIGURES = {
    "success": "exploration-success.png",
    "coverage": "exploration-coverage.png",
    "steps": "exploration-steps.png",
}


@dataclass
class ExploreResult:
    report: Path
    failed: list[str]


def study_config(scale: str) -> Path:
    from flightuq.workflows.sweep import shipped_or_file

    return shipped_or_file(scale, EXPLORE_SCALES)


def explore(options: ExploreOptions, say: Callable[[str], None] = print) -> ExploreResult:
    """Sweep (unless report_only), then measure and report."""
    from flightuq.workflows.sweep import report_source, sweep_study

    if options.report_only is not None:
        source = report_source(options.report_only)
        check_ladder(source)
        return ExploreResult(build_report(source, options.out or source, say), [])
    from flightuq.study.grid import load_plan

    config = study_config(options.scale)
    plan = load_plan(config)  # a bad config fails here, before anything is written
    folder = (
        options.out
        or Path("runs") / f"explore-{options.scale if options.scale in EXPLORE_SCALES else plan.name}"
    )
    result = sweep_study(config, folder, options, say)
    return ExploreResult(build_report(folder, folder, say), result.failed)


def check_ladder(source: Path) -> None:
    """ConfigError unless the runs under `source` are an exploration study's: sparse tasks (no heading
    shaping) with evaluations during training, which every measure of the report is made of."""
    from flightuq.study.data import load_runs

    for run in load_runs(source):
        heading = (run.scenario or {}).get("reward", {}).get("heading_weight")
        interval = run.config.get("eval_interval", 0)
        if heading != 0 or not interval:
            why = "no scenario record" if run.scenario is None else f"heading_weight = {heading}"
            raise ConfigError(
                f"--report-only {source}: {run.key} is not an exploration study run ({why}, evaluations "
                f"every {interval} steps); allowed: a folder of `flightuq explore` runs (sparse rewards, "
                "heading_weight = 0, with eval_interval > 0). For a paper study use `flightuq reproduce "
                "--report-only`"
            )


def build_report(source: Path, out: Path, say: Callable[[str], None] = print) -> Path:
    """Measures, verdicts, figures and report.md of the run folders under `source`, into `out`."""
    from flightuq.study import exploration_figures as figures
    from flightuq.study.data import load_runs
    from flightuq.study.exploration import measure_run, study_verdicts

    runs = load_runs(source)
    runs = [r for r in runs if r.scenario is not None]
    if not runs:
        raise ConfigError(f"{source}: no run folders (with config.json, metrics.jsonl, scenario.json) in it")
    out.mkdir(parents=True, exist_ok=True)
    measures = sorted(
        (measure_run(r) for r in runs), key=lambda m: (m.distance_deg, m.rule, m.lambda_e, m.seed)
    )
    verdicts = study_verdicts(measures)
    folders = {r.key: r.folder for r in runs}
    maps = coverage_maps(measures, verdicts, folders, {r.key: r.scenario for r in runs})
    drawn = {
        "success": figures.success_figure(measures, out / FIGURES["success"]).path,
        "coverage": figures.coverage_figure(maps, out / FIGURES["coverage"]).path,
        "steps": figures.steps_figure(measures, out / FIGURES["steps"]).path,
    }
    scenarios = {m.distance_deg: m.scenario for m in measures}
    reach = {d: random_reach(name, RANDOM_EPISODES, seed=0) for d, name in sorted(scenarios.items())}
    title, description, statuses = _study_text(source)
    atomic_write(out / "measures.json", json.dumps([asdict(m) for m in measures], indent=2))
    atomic_write(out / "verdicts.json", json.dumps(_verdicts_json(verdicts), indent=2))
    text = render_report(title, description, source, measures, verdicts, maps, reach, drawn, out, statuses)
    atomic_write(out / "report.md", text)
    by_distance = ", ".join(f"{d:g}°: {v}" for d, v in verdicts.by_distance.items())
    say(f"report in {out / 'report.md'} (claim {verdicts.overall}; {by_distance or 'no cells'})")
    return out / "report.md"


def best_cell(measures: Sequence[RunMeasures], distance: float) -> tuple[float, str] | None:
    """The (lambda_e > 0, rule) at `distance` with the fewest median steps to 90 % (not reached: inf), ties
    broken by the larger median coverage at a third of the budget; None without such runs."""
    import numpy as np

    from flightuq.study.exploration import median_steps

    cells: dict[tuple[float, str], list[RunMeasures]] = {}
    for m in measures:
        if m.distance_deg == distance and m.lambda_e > 0:
            cells.setdefault((m.lambda_e, m.rule), []).append(m)
    if not cells:
        return None

    def score(item: tuple[tuple[float, str], list[RunMeasures]]) -> tuple[float, float]:
        runs = item[1]
        cover = [m.coverage_third for m in runs if m.coverage_third is not None]
        return median_steps(m.to_target for m in runs), -(float(np.median(cover)) if cover else 0.0)

    return min(cells.items(), key=score)[0]


def coverage_maps(
    measures: Sequence[RunMeasures],
    verdicts: StudyVerdicts,
    folders: dict[str, Path | None],
    scenarios: dict[str, dict[str, Any] | None],
) -> list[CoverageMap]:
    """Per distance: lambda_e = 0 and the best lambda_e (`best_cell`), the lowest seed both have, the same rule,
    each map of the first N transitions of its buffer with N the smaller buffer of the two (the same step)."""
    from flightuq.run_files import parse_run_scenario
    from flightuq.study.exploration import (
        coverage_counts,
        coverage_edges,
        coverage_fraction,
        positions_from_observations,
        read_observations,
    )
    from flightuq.study.exploration_figures import CoverageMap

    out = []
    for distance in sorted({m.distance_deg for m in measures}):
        best = best_cell(measures, distance)
        if best is None:
            continue
        lam, rule = best
        pairs = {}
        for m in measures:
            if m.distance_deg == distance and m.rule == rule and m.lambda_e in (0.0, lam) and m.buffer_steps:
                pairs.setdefault(m.seed, {})[m.lambda_e] = m
        seeds = sorted(s for s, p in pairs.items() if len(p) == 2 or lam == 0.0)
        if not seeds:
            continue
        chosen = [pairs[seeds[0]][0.0], pairs[seeds[0]][lam]]
        step = min(m.buffer_steps for m in chosen)
        for m in chosen:
            folder, data = folders.get(m.key), scenarios.get(m.key)
            if folder is None or data is None:
                continue
            scenario = parse_run_scenario(data, m.key)
            obs = read_observations(folder)
            if obs is None:
                continue
            det = scenario.detectors[0]
            lat, lon = positions_from_observations(
                obs[:step], det.lat_deg, det.lon_deg, scenario.observation.distance_scale_m
            )
            counts = coverage_counts(lat, lon, m.goal_lon_deg)
            lat_edges, lon_edges = coverage_edges(m.goal_lon_deg)
            out.append(
                CoverageMap(
                    distance_deg=distance,
                    label=f"{distance:g}° goal: λe = {m.lambda_e:g}, {m.rule}, seed {m.seed}",
                    step=step,
                    counts=counts,
                    lat_edges=lat_edges,
                    lon_edges=lon_edges,
                    coverage=coverage_fraction(counts),
                    goal_lon_deg=m.goal_lon_deg,
                    start=(sum(scenario.start.lat_deg) / 2, sum(scenario.start.lon_deg) / 2),
                    detector=(det.lat_deg, det.lon_deg, det.range_m),
                )
            )
    return out


def random_reach(scenario: str, episodes: int, seed: int = 0) -> dict[str, float]:
    """How often uniform random actions (a fresh draw each decision, what the trainer flies for its first
    `learning_starts` steps) reach the goal line: rates of the outcomes and the mean decisions, kinematic."""
    import numpy as np

    from flightuq.controllers.base import FunctionController
    from flightuq.episodes.batched import fly_batch
    from flightuq.registration import KINEMATIC_ID, make_vector_env
    from flightuq.scenario import load_scenario

    rng = np.random.default_rng(seed)
    policy = FunctionController(lambda obs: rng.uniform(-1.0, 1.0, size=(len(obs), 1)), name="random")
    env = make_vector_env(KINEMATIC_ID, episodes, load_scenario(scenario))
    try:
        flown = fly_batch(env, policy, seed=seed)
    finally:
        env.close()
    outcomes = [e.outcome for e in flown]
    return {
        "episodes": episodes,
        "success": outcomes.count("success") / episodes,
        "detected": outcomes.count("detected") / episodes,
        "truncated": outcomes.count("truncated") / episodes,
        "mean_decisions": float(np.mean([e.decisions for e in flown])),
    }


# ---- report.md


def render_report(
    title: str,
    description: str,
    source: Path,
    measures: Sequence[RunMeasures],
    verdicts: StudyVerdicts,
    maps: Sequence[CoverageMap],
    reach: dict[float, dict[str, float]],
    figures: dict[str, Path],
    out: Path,
    statuses: dict[str, str],
) -> str:
    from flightuq.study import exploration as ex

    lines = [f"# {title}", ""]
    if description:
        lines += [description, ""]
    lines += _design(measures, source)
    lines += [
        "## Verdicts",
        "",
        f"**The claim (the bonus simplifies reward design): {verdicts.overall}.** "
        f"Rule: held if the bonus helped at a majority of goal distances and hurt at none; not held if it "
        f"helped at none; else inconclusive.",
        "",
        "| goal distance | scenario | random policy reaches it | verdict | cells helped / hurt / no effect |",
        "|---:|:---|---:|:---|:---|",
    ]
    scen = {m.distance_deg: m.scenario for m in measures}
    for d, verdict in verdicts.by_distance.items():
        cells = [c for c in verdicts.cells if c.distance_deg == d]
        counts = " / ".join(
            str(sum(c.status == s for c in cells)) for s in (ex.HELPED, ex.HURT, ex.NO_EFFECT)
        )
        r = reach.get(d)
        shown = f"{100 * r['success']:.1f} %" if r else "-"
        lines.append(f"| {d:g}° | {scen[d]} | {shown} | **{verdict}** | {counts} |")
    lines += [
        "",
        f"Per cell, seed s of λe > 0 against seed s of λe = 0 (same distance and rule): *faster* when it reaches "
        f"{100 * ex.SUCCESS_TARGET:.0f} % evaluation success in ≤ {ex.SPEEDUP:g}× the steps, or where λe = 0 "
        "does not; *slower* the reverse. A cell helped (hurt) when faster (slower) on more than half of its "
        "seeds.",
        "",
        "| goal | λe | rule | steps to 90 %, λe > 0 vs λe = 0, per seed | faster / slower / seeds | verdict |",
        "|---:|---:|:---|:---|:---|:---|",
    ]
    for c in verdicts.cells:
        per_seed = "; ".join(
            f"s{s}: {_steps(a)} vs {_steps(b)} ({what})" for s, (a, b, what) in c.per_seed.items()
        )
        lines.append(
            f"| {c.distance_deg:g}° | {c.lambda_e:g} | {c.rule} | {per_seed} | {c.faster} / {c.slower} / "
            f"{len(c.per_seed)} | **{c.status}** |"
        )
    lines += ["", *_measures_table(measures), ""]
    lines += _figures(figures, maps, out)
    lines += _take_away(measures, verdicts)
    notes = _notes(measures, verdicts, statuses)
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return "\n".join(lines).rstrip() + "\n"


def _design(measures: Sequence[RunMeasures], source: Path) -> list[str]:
    from flightuq.study import exploration as ex
    from flightuq.study.data import load_runs

    runs = load_runs(source)
    agent = runs[0].agent if runs else {}
    config = runs[0].config if runs else {}
    distances = sorted({(m.distance_deg, m.scenario) for m in measures})
    lambdas = sorted({m.lambda_e for m in measures})
    rules = sorted({m.rule for m in measures})
    seeds = sorted({m.seed for m in measures})
    budgets = sorted({m.budget for m in measures})
    lat_edges, _ = ex.coverage_edges(0.0)
    return [
        "## Design",
        "",
        "- Tasks: the paper scenario without its heading shaping (`heading_weight = 0`: only the success bonus "
        "and the expected detection cost), the goal line at "
        + ", ".join(f"{d:g}° (`{name}`)" for d, name in distances)
        + " west of the start.",
        f"- Agents: λe ∈ {{{', '.join(f'{x:g}' for x in lambdas)}}}, schedule `{agent.get('lambda_e_schedule')}` "
        f"with decay time {agent.get('lambda_e_decay_steps', 0):,} steps, target rules "
        f"{', '.join(f'`{r}`' for r in rules)}, seeds {', '.join(map(str, seeds))}; runs stop on a runaway "
        f"(`stop_on_runaway = {str(config.get('stop_on_runaway', False)).lower()}`).",
        f"- Budget {', '.join(f'{b:,}' for b in budgets)} env steps per run; evaluations every "
        f"{config.get('eval_interval', 0):,} steps of {config.get('eval_episodes', 0)} episodes "
        "(deterministic policy).",
        f"- Measures: steps to the first evaluation with a success and to the first of {ex.CONSECUTIVE} "
        f'evaluations in a row at ≥ {100 * ex.SUCCESS_TARGET:.0f} % ("not reached" when never, censored at '
        "the budget), final success "
        f"(the last evaluation), the share of {ex.COVERAGE_CELL_DEG:g}° cells holding a replay-buffer state "
        f"over lat [{lat_edges[0]:g}, {lat_edges[-1]:g}] × lon [goal − {ex.COVERAGE_PAST_GOAL_DEG:g}, "
        f"{ex.COVERAGE_EAST_DEG:g}] (positions rebuilt from the observations), at a third of the budget and at "
        "the end, and runaways.",
        "",
    ]


def _measures_table(measures: Sequence[RunMeasures]) -> list[str]:
    """Per (distance, lambda_e, rule): median and min-max over seeds of each measure."""
    from flightuq.study.exploration import median_steps

    groups: dict[tuple[float, float, str], list[RunMeasures]] = {}
    for m in measures:
        groups.setdefault((m.distance_deg, m.lambda_e, m.rule), []).append(m)
    lines = [
        "## Measures per cell (median [min–max] over seeds)",
        "",
        "| goal | λe | rule | seeds | first success | steps to 90 % (reached) | 90 % held to the end "
        "(reached) | final success | coverage at ⅓ budget | coverage at end | runaways |",
        "|---:|---:|:---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for (d, lam, rule), runs in sorted(groups.items()):
        first = [m.first_success for m in runs]
        target = [m.to_target for m in runs]
        held = [m.sustained for m in runs]
        reached = sum(t is not None for t in target)
        kept = sum(t is not None for t in held)
        lines.append(
            f"| {d:g}° | {lam:g} | {rule} | {len(runs)} | {_spread_steps(first, median_steps(first))} | "
            f"{_spread_steps(target, median_steps(target))} ({reached}/{len(runs)}) | "
            f"{_spread_steps(held, median_steps(held))} ({kept}/{len(runs)}) | "
            f"{_spread([m.final_success for m in runs], pct=True)} | "
            f"{_spread([m.coverage_third for m in runs], pct=True)} | "
            f"{_spread([m.coverage_final for m in runs], pct=True)} | {sum(m.runaway for m in runs)} |"
        )
    return lines


def _figures(figures: dict[str, Path], maps: Sequence[CoverageMap], out: Path) -> list[str]:
    def rel(path: Path) -> str:
        try:
            return str(path.relative_to(out))
        except ValueError:
            return str(path)

    shown = ", ".join(f"{m.label} ({100 * m.coverage:.1f} % at step {m.step:,})" for m in maps)
    return [
        "## Figures",
        "",
        "Success against steps per λe (median over seeds, min–max band; a cross where a run stopped as a runaway):",
        "",
        f"![success]({rel(figures['success'])})",
        "",
        f"Replay-buffer coverage of λe = 0 and the best λe at the same step: {shown or 'none drawn'}.",
        "",
        f"![coverage]({rel(figures['coverage'])})",
        "",
        "Steps to 90 % success against the goal distance (each seed a point; open triangles: not reached by the "
        "budget):",
        "",
        f"![steps]({rel(figures['steps'])})",
        "",
    ]


def _take_away(measures: Sequence[RunMeasures], verdicts: StudyVerdicts) -> list[str]:
    """What a user should take from it, in sentences built from the verdicts and measures (no number typed
    here)."""
    # One function (over 80 lines): one sentence per goal distance and one for the whole, in report order,
    # each reading the same per-distance groups of measures.
    from flightuq.study import exploration as ex

    seeds = len({m.seed for m in measures})
    lines = ["## What a user should take from it", ""]
    helped = [d for d, v in verdicts.by_distance.items() if v == ex.HELPED]
    hurt = [d for d, v in verdicts.by_distance.items() if v in (ex.HURT, ex.MIXED)]
    # Where lambda_e = 0 learns the sparse task itself, there is nothing for the bonus to simplify.
    alone = [
        d
        for d in verdicts.by_distance
        if all(m.to_target is not None for m in measures if m.distance_deg == d and m.lambda_e == 0.0)
        and any(m.distance_deg == d and m.lambda_e == 0.0 for m in measures)
    ]
    never = [
        d for d in verdicts.by_distance if all(m.to_target is None for m in measures if m.distance_deg == d)
    ]
    for d in verdicts.by_distance:
        base = [m.to_target for m in measures if m.distance_deg == d and m.lambda_e == 0.0]
        med = ex.median_steps(base)
        finals = {
            lam: _spread(
                [m.final_success for m in measures if m.distance_deg == d and m.lambda_e == lam], pct=True
            )
            for lam in sorted({m.lambda_e for m in measures if m.distance_deg == d})
        }
        ends = ", ".join(f"λe = {lam:g}: {shown}" for lam, shown in finals.items())
        if d in never:
            what = "no agent, with the bonus or without, reached 90 % success within the budget"
        elif d in alone:
            what = (
                f"λe = 0 reaches 90 % success ({ex.CONSECUTIVE} evaluations in a row) on every seed "
                f"(median {med:,.0f} steps)"
            )
        else:
            what = "λe = 0 does not reach 90 % success on every seed"
        lines.append(
            f"- At {d:g}°: {what}. Verdict: the bonus **{verdicts.by_distance[d]}**. Final success (all rules, "
            f"median over runs): {ends}."
        )
    lines.append("")
    if verdicts.overall == ex.CLAIM_HELD:
        lines.append(
            "Overall the annealed bonus let agents learn the sparse task sooner at most goal distances "
            f"({', '.join(f'{d:g}°' for d in helped)}) and slowed none: on this ladder a sparser reward plus "
            "λe u_e stood in for the heading shaping, at the λe of the cells that helped."
        )
    elif verdicts.overall == ex.CLAIM_NOT_HELD:
        lines.append(
            "Overall the annealed bonus brought 90 % success sooner at no goal distance: on this ladder λe u_e "
            "is no substitute for reward design."
            + (" Where the sparse reward was learned without it, it was not needed." if alone else "")
            + (
                " Where λe = 0 did not learn it, the bonus did not make up the difference."
                if len(alone) < len(verdicts.by_distance)
                else ""
            )
        )
    else:
        lines.append(
            "Overall the bonus helped at some goal distances ("
            + (", ".join(f"{d:g}°" for d in helped) or "none")
            + ") and not at others (hurt or mixed at "
            + (", ".join(f"{d:g}°" for d in hurt) or "none")
            + "): whether λe u_e simplifies the reward depends on the task; check it on the task at hand."
        )
    touched = [m for m in measures if m.to_target is not None]
    lost = [m for m in touched if m.sustained is None]
    if lost:
        lines.append(
            f"{len(lost)} of the {len(touched)} runs that reached 90 % did not hold it to the end: there, steps "
            "to 90 % (the verdicts' measure) dates a peak, not a learned task; read the final success beside it."
        )
    runaways = sum(m.runaway for m in measures)
    if runaways:
        lines.append(
            f"{runaways} of {len(measures)} runs were stopped as runaways (λe "
            + ", ".join(sorted({f"{m.lambda_e:g}" for m in measures if m.runaway}))
            + "): a large λe can wreck the critics even when annealed."
        )
    if seeds < 3:
        lines.append(f"With {seeds} seed(s) per cell these verdicts are a pipeline check, not a result.")
    return [*lines, ""]


def _notes(measures: Sequence[RunMeasures], verdicts: StudyVerdicts, statuses: dict[str, str]) -> list[str]:
    notes = []
    for m in measures:
        if m.steps_done < m.budget and not m.runaway:
            notes.append(
                f"{m.key}: stopped at step {m.steps_done:,} of {m.budget:,} ({statuses.get(m.key, 'unfinished')})"
            )
        if not m.buffer_steps:
            notes.append(f"{m.key}: no replay buffer (final or checkpoint): no coverage")
    for key in verdicts.unpaired:
        notes.append(f"{key}: no λe = 0 run of the same distance, rule and seed to compare with")
    for key, status in statuses.items():
        if status == "failed":
            notes.append(f"{key}: failed (see its sweep-run.json); left out")
    return notes


def _study_text(source: Path) -> tuple[str, str, dict[str, str]]:
    """(title, description, sweep status per run key) from the study folder's sweep.toml and summary.json."""
    name, description = source.resolve().name, ""
    path = source / "sweep.toml"
    if path.is_file():
        data = read_toml(path)
        name = data.get("sweep", {}).get("name", name)
        description = str(data.get("study", {}).get("description", ""))
    statuses = {}
    summary = source / "summary.json"
    if summary.is_file():
        try:
            statuses = {k: v.get("status", "") for k, v in json.loads(summary.read_text()).items()}
        except (OSError, ValueError, AttributeError) as e:
            raise ConfigError(f"{summary}: not a sweep summary (a JSON object of runs by key): {e}") from e
    return f"Exploration study: {name}", description, statuses


def _verdicts_json(verdicts: StudyVerdicts) -> dict[str, Any]:
    return {
        "overall": verdicts.overall,
        "by_distance": {f"{d:g}": v for d, v in verdicts.by_distance.items()},
        "cells": [
            {
                "distance_deg": c.distance_deg,
                "lambda_e": c.lambda_e,
                "rule": c.rule,
                "status": c.status,
                "per_seed": {
                    str(s): {"with": a, "without": b, "says": w} for s, (a, b, w) in c.per_seed.items()
                },
            }
            for c in verdicts.cells
        ],
        "unpaired": list(verdicts.unpaired),
    }


def _steps(value: int | None) -> str:
    return "not reached" if value is None else f"{value:,}"


def _spread_steps(values: Sequence[int | None], median: float) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return _steps(values[0])
    reached = [v for v in values if v is not None]
    low = f"{min(reached):,}" if reached else "not reached"
    high = "not reached" if len(reached) < len(values) else f"{max(reached):,}"
    mid = "not reached" if math.isinf(median) else f"{median:,.0f}"
    return f"{mid} [{low}–{high}]"


def _spread(values: Sequence[float | None], pct: bool = False) -> str:
    xs = [v for v in values if v is not None]
    if not xs:
        return "-"
    scale, unit = (100.0, " %") if pct else (1.0, "")
    xs = sorted(x * scale for x in xs)
    mid = xs[len(xs) // 2] if len(xs) % 2 else (xs[len(xs) // 2 - 1] + xs[len(xs) // 2]) / 2
    if len(xs) == 1:
        return f"{mid:.0f}{unit}" if pct else f"{mid:g}"
    return f"{mid:.0f}{unit} [{xs[0]:.0f}–{xs[-1]:.0f}]"
