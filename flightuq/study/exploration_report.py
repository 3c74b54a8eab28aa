"""The exploration study's report.md: its design, verdicts with their CIs and noise floor, the measures
table, the figures and what a reader should take from them; every number from the measures given."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightuq.errors import ConfigError
from flightuq.fileio import read_toml
from flightuq.study.statistics import MIN_SEEDS

if TYPE_CHECKING:
    from flightuq.study.exploration import RunMeasures, StudyVerdicts
    from flightuq.study.exploration_figures import CoverageMap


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
        "Rule: held if the bonus helped at a majority of goal distances and hurt at none; not held if every "
        "distance shows no effect or harm (by the cells' CIs); else inconclusive.",
        "",
        "| goal distance | scenario | random policy reaches it | verdict "
        "| cells helped / hurt / no effect / inconclusive |",
        "|---:|:---|---:|:---|:---|",
    ]
    scen = {m.distance_deg: m.scenario for m in measures}
    for d, verdict in verdicts.by_distance.items():
        cells = [c for c in verdicts.cells if c.distance_deg == d]
        counts = " / ".join(
            str(sum(c.status == s for c in cells))
            for s in (ex.HELPED, ex.HURT, ex.NO_EFFECT, ex.INCONCLUSIVE)
        )
        r = reach.get(d)
        shown = f"{100 * r['success']:.1f} %" if r else "-"
        lines.append(f"| {d:g}° | {scen[d]} | {shown} | **{verdict}** | {counts} |")
    margin = -math.log(ex.SPEEDUP)
    lines += [
        "",
        f"Per cell, seed s of λe > 0 paired with seed s of λe = 0 (same distance and rule). Steps: the bootstrap "
        f"95 % CI over seeds of the mean log(steps to {100 * ex.SUCCESS_TARGET:.0f} % with / without), not "
        f"reached counted at the budget, a seed where neither arm reached it left out; *helped* when the CI lies wholly below −{margin:.2f} (log {ex.SPEEDUP:g}: "
        f"a quarter fewer steps), *hurt* when wholly above +{margin:.2f}, *no effect* when wholly between, "
        f"*inconclusive* when it straddles a margin or rests on under {MIN_SEEDS} seeds. Area: the same "
        f"rule on the difference of the success area (mean evaluation success over the run) with margin "
        f"±{ex.AREA_MARGIN:g}. n = seeds × (evaluations × episodes) of the λe > 0 arm.",
        "",
        "| goal | λe | rule | steps to 90 %, λe > 0 vs λe = 0, per seed | faster / slower / seeds "
        "| log step ratio, 95 % CI | verdict | success area Δ, 95 % CI | area verdict |",
        "|---:|---:|:---|:---|:---|:---|:---|:---|:---|",
    ]
    for c in verdicts.cells:
        per_seed = "; ".join(
            f"s{s}: {_steps(a)} vs {_steps(b)} ({what})" for s, (a, b, what) in c.per_seed.items()
        )
        lines.append(
            f"| {c.distance_deg:g}° | {c.lambda_e:g} | {c.rule} | {per_seed} | {c.faster} / {c.slower} / "
            f"{len(c.per_seed)} | {_ci(c.steps_ci, c.episodes)} | **{c.status}** | {_ci(c.area_ci, c.episodes)} "
            f"| {c.area_status} |"
        )
    lines += [
        "",
        "Noise floor: two runs of one configuration (λe = 0, the same distance and rule, seeds and replicates) "
        "differ by up to:",
        "",
        "| goal | rule | λe = 0 seeds | |log step ratio| | success area |",
        "|---:|:---|---:|---:|---:|",
    ]
    for f in verdicts.noise:
        lines.append(
            f"| {f.distance_deg:g}° | {f.rule} | {f.seeds} "
            f"| {'none reached 90 %' if f.log_steps is None and f.seeds > 1 else _g(f.log_steps, '.2f')} "
            f"| {_g(f.area, '.3f')} |"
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
        "(reached) | final success | success area | coverage at ⅓ budget | coverage at end | runaways |",
        "|---:|---:|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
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
            f"{_spread([m.success_area for m in runs], pct=True)} | "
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
        "Success against steps per λe, a panel per goal and target rule (median over seeds at each nominal "
        "evaluation step, band between their quartiles; n seeds "
        "in the legend; a cross where a run stopped as a runaway):",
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
            f"- At {d:g}°: {what}. Verdict: {_verdict_words(verdicts.by_distance[d])}. Final success (all rules, "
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
    elif unsettled := [d for d, v in verdicts.by_distance.items() if v == ex.INCONCLUSIVE]:
        lines.append(
            f"Overall inconclusive: at {', '.join(f'{d:g}°' for d in unsettled)} the seeds' CIs straddle the "
            "margins, so these runs cannot say whether the bonus helped there"
            + (f"; it helped at {', '.join(f'{d:g}°' for d in helped)}" if helped else "")
            + (f"; it hurt or was mixed at {', '.join(f'{d:g}°' for d in hurt)}" if hurt else "")
            + "."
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
    if seeds < MIN_SEEDS:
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


def study_text(source: Path) -> tuple[str, str, dict[str, str]]:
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


def verdicts_json(verdicts: StudyVerdicts) -> dict[str, Any]:
    return {
        "overall": verdicts.overall,
        "by_distance": {f"{d:g}": v for d, v in verdicts.by_distance.items()},
        "cells": [
            {
                "distance_deg": c.distance_deg,
                "lambda_e": c.lambda_e,
                "rule": c.rule,
                "status": c.status,
                "steps_ci": c.steps_ci.to_dict() if c.steps_ci is not None else None,
                "area_status": c.area_status,
                "area_ci": c.area_ci.to_dict() if c.area_ci is not None else None,
                "episodes": c.episodes,
                "per_seed": {
                    str(s): {"with": a, "without": b, "says": w} for s, (a, b, w) in c.per_seed.items()
                },
            }
            for c in verdicts.cells
        ],
        "unpaired": list(verdicts.unpaired),
        "noise": [asdict(f) for f in verdicts.noise],
    }


def _verdict_words(status: str) -> str:
    from flightuq.study.exploration import INCONCLUSIVE

    if status == INCONCLUSIVE:
        return "**inconclusive** (no cell's CI clears its margins)"
    return f"the bonus **{status}**"


def _ci(interval: Any, episodes: int) -> str:
    if interval is None:
        return "-"
    n = f"n = {interval.agents} × {episodes}" if episodes > 1 else f"n = {interval.agents}"
    if not interval.from_enough_seeds:
        return f"{interval.estimate:+.2f} ({n}: no CI under {MIN_SEEDS} seeds)"
    return f"{interval.estimate:+.2f} [{interval.low:+.2f}, {interval.high:+.2f}] ({n})"


def _g(value: float | None, fmt: str) -> str:
    return "-" if value is None else f"{value:{fmt}}"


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
