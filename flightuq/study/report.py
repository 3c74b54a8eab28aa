"""report.md: for each finding its numbers with their spread over seeds, its verdict and how many seeds
support it, the likely reason where it did not hold; the extended grid; the final agents on both backends;
the thresholds the verdicts used; and what was not produced, with why."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightuq.study.data import RunData, StudyData
from flightuq.study.extended import GridRow, onsets, shaping_scale
from flightuq.study.findings import agent_label, field_ratio
from flightuq.study.verdicts import HELD, NOT_RUN, THRESHOLDS, Verdict


@dataclass
class ReportInputs:
    title: str
    source: Path
    study: StudyData
    verdicts: Sequence[Verdict]
    rows: Sequence[GridRow]
    outputs: dict[str, Path] = field(default_factory=dict)  # name -> file
    notes: list[str] = field(default_factory=list)  # what was skipped, and why
    scale_note: str = ""


def render(inputs: ReportInputs) -> str:
    study = inputs.study
    parts = [
        f"# {inputs.title}",
        "",
        f"Built {time.strftime('%Y-%m-%d %H:%M')} from `{os.path.relpath(inputs.source)}`: {len(study.runs)} runs, "
        f"{len(study.main)} of them the paper's four agents ({len(study.seeds())} seed(s)), "
        f"{len(study.lambda_one)} with lambda_e = 1, {len(study.extended)} in the extended grid.",
    ]
    if inputs.scale_note:
        parts += ["", inputs.scale_note]
    parts += ["", *_design(study), "", *_scale(study, inputs.rows), "", *_summary(inputs.verdicts)]
    for v in inputs.verdicts:
        parts += ["", *_finding(v, study, inputs.rows)]
    parts += ["", *_grid(inputs.rows), "", *_backends(study), "", *_thresholds(), "", *_outputs(inputs)]
    return "\n".join(parts) + "\n"


def _design(study: StudyData) -> list[str]:
    lines = [
        "## Design",
        "",
        "| agent | seeds | steps done / planned | schedule | decay T | target rule |",
        "|---|---|---|---|---|---|",
    ]
    for lam, by_seed in study.agents().items():
        runs = list(by_seed.values())
        r = runs[0]
        steps = ", ".join(f"{x.steps_done:,}/{x.total_steps:,}" for x in runs)
        lines.append(
            f"| {agent_label(lam)} (lambda_e {lam:g}) | {', '.join(str(s) for s in by_seed)} | {steps} | "
            f"{r.schedule} | {r.agent.get('lambda_e_decay_steps', '?'):,} | {r.target_rule} |"
        )
    lines += [
        "",
        f"Field snapshots (Figure 3, findings 2-3) at steps {', '.join(f'{s:,}' for s in study.field_steps)}.",
    ]
    return lines


def _scale(study: StudyData, rows: Sequence[GridRow]) -> list[str]:
    s = shaping_scale(study)
    lines = ["## The size of the exploration bonus here"]
    if s is None:
        return [*lines, "", "No Agent+0 u_e records."]
    bonus = ", ".join(f"{agent_label(lam)}: {b:.2g}" for lam, b in s["bonus"].items())
    lines += [
        "",
        f"Agent+0's median batch u_e is {s['median_u_e']:.3g}, so lambda_e u_e adds per decision {bonus} "
        f"(the heading reward is at most 1, the success bonus 100). The default pair_min target takes the lower "
        f"of two members, E = mean - sigma/sqrt(pi): about {s['pair_min_pessimism']:.3g} per bootstrap at "
        "this spread, "
        + (
            f"{s['pair_min_pessimism'] / max(s['bonus'][1e-3], 1e-300):.0f}x the bonus at lambda_e = 1e-3."
            if 1e-3 in s["bonus"]
            else "against which the bonuses above are to be read."
        ),
    ]
    on = onsets(list(rows))
    if on:
        lines += ["", "Where lambda_e starts to matter (extended grid): " + "; ".join(on) + "."]
    return lines


def _summary(verdicts: Sequence[Verdict]) -> list[str]:
    lines = [
        "## Findings",
        "",
        "A verdict rests on per-seed values: the bootstrap 95 % CI of their mean over seeds against the rule's "
        "threshold; a CI that straddles it, or one from under three seeds, is *inconclusive*. The noise floor is "
        "how far the same value lies apart for two seeds of Agent+0 (one configuration, replicates included).",
        "",
        "| # | claim | verdict | seeds | 95 % CI against the threshold (n; noise floor) |",
        "|---|---|---|---|---|",
    ]
    for v in verdicts:
        numbers = "; ".join(e.text() for e in v.evidence) or v.note
        lines.append(f"| {v.finding} | {v.claim} | **{v.status}** | {v.support_text()} | {numbers} |")
    return lines


def _finding(v: Verdict, study: StudyData, rows: Sequence[GridRow]) -> list[str]:
    lines = [f"### Finding {v.finding}: {v.status}", "", f"Claim: {v.claim}."]
    if v.criterion:
        lines += ["", f"Criterion: {v.criterion}."]
    if v.evidence:
        lines += ["", *(f"- {e.text()}" for e in v.evidence)]
    if v.measures:
        lines += ["", *(f"- {m.name}: {m.text()}" for m in v.measures)]
    if v.details:
        lines += ["", *(f"- {d}" for d in v.details)]
    reason = v.note or (likely_reason(v, study, rows) if v.status not in (HELD, NOT_RUN) else "")
    if reason:
        lines += ["", ("Not run: " if v.status == NOT_RUN else "Likely reason: ") + reason]
    return lines


def likely_reason(v: Verdict, study: StudyData, rows: Sequence[GridRow]) -> str:
    """Why a finding did not hold or stayed inconclusive, from what was measured (not a guess beyond it)."""
    s = shaping_scale(study)
    weak = ""
    if s is not None and 1e-3 in s["bonus"]:
        weak = (
            f"the bonus lambda_e u_e is ~{s['bonus'][1e-3]:.1g} per decision at lambda_e = 1e-3, "
            f"{s['pair_min_pessimism'] / max(s['bonus'][1e-3], 1e-300):.0f}x smaller than pair_min's pessimism "
            "and far below the reward, so the agents' data hardly differ with lambda_e"
        )
    tried = [r for r in rows if r.run.lambda_e > 0]  # the runs `onsets` reads
    where = ""
    if any(r.effect_seen or r.run.failed for r in tried):
        where = "; the extended grid below shows where lambda_e starts to matter"
    elif tried:
        where = "; in the grid below no lambda_e moved u_e beyond the seeds' spread or broke a run"
    if v.finding in (2, 3) and _still_rising(study):
        weak = (
            "Agent+0's field-mean u_e was still rising between the first two snapshots, so there was no "
            "reduction like the paper's to compare" + (f"; also {weak}" if weak else "")
        )
    if v.finding in (1, 2, 3):
        return (weak or "the seeds disagree") + where + "."
    if v.finding == 4:
        ref = [r for r in study.main if r.lambda_e == 0]
        low = [r for r in ref if (r.final.get("kinematic") or {}).get("success_rate", 1.0) < 0.9]
        return (
            "Agent+0 itself misses the target at this budget: too few steps."
            if low
            else "see the per-seed lines."
        )
    if v.finding == 5:
        return (
            "u_e stays small here, so at lambda_e = 1 (annealed) the bonus cannot outgrow the reward"
            + where
            + "."
        )
    return ""


def _still_rising(study: StudyData) -> bool:
    steps = study.field_steps
    ratios = (
        [field_ratio(r, steps[0], steps[1]) for r in study.main if r.lambda_e == 0] if len(steps) > 1 else []
    )
    return any(x is not None and x >= 1 for x in ratios)


def _grid(rows: Sequence[GridRow]) -> list[str]:
    lines = [
        "## Extended grid (every run)",
        "",
        "| run | schedule | target | lambda_e | seed | steps | success | max u_e | max mean Q | u_e vs lambda_e=0 | diverged / runaway |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        r = row.run
        lines.append(
            f"| {r.key} | {r.schedule} | {r.target_rule} | {r.lambda_e:g} | {r.seed} | {r.steps_done:,} | "
            f"{_pct(row.success)} | {_g(row.max_u_e)} | {_g(row.max_q)} | {_ratio(row)} | {_broke(r)} |"
        )
    on = onsets(list(rows))
    if on:
        lines += ["", *(f"- {line}" for line in on)]
    return lines


def _backends(study: StudyData) -> list[str]:
    lines = [
        "## Final agents on both backends",
        "",
        "The paper's figures are kinematic; the same final agents flown on JSBSim, from the same starts.",
        "",
        "| run | kinematic success / detected (episodes) | same starts kinematic | JSBSim | gap (JSBSim - kinematic) |",
        "|---|---|---|---|---|",
    ]
    any_row = False
    for run in study.runs:
        kin = run.final.get("kinematic")
        if kin is None:
            continue
        any_row = True
        starts, jsb = run.final.get("kinematic_starts"), run.final.get("jsbsim")
        gap = (
            f"{_pts(jsb['success_rate'] - starts['success_rate'])} success, "
            f"{_pts(jsb['detection_rate'] - starts['detection_rate'])} detected"
            if jsb and starts
            else "-"
        )
        lines.append(f"| {run.key} | {_sd(kin)} | {_sd(starts)} | {_sd(jsb)} | {gap} |")
    if not any_row:
        lines.append("| (no final models evaluated) | | | | |")
    return lines


def _thresholds() -> list[str]:
    return [
        "## Verdict thresholds",
        "",
        "Fixed in code (flightuq/study/verdicts.py) with their reasons; the rules of findings 2 and 3 were made "
        "stricter after the long and the quick run, to demand what the paper claims, finding 1 reads fall times "
        "at a shared level, and every rule went from a majority of seeds to the 95 % CI over them "
        "(docs/reproduction).",
        "",
        *(f"- {t.name} = {t.value:.3g}: {t.reason}" for t in THRESHOLDS.values()),
    ]


def _outputs(inputs: ReportInputs) -> list[str]:
    lines = ["## Outputs", ""]
    lines += [f"- {name}: `{path.name}`" for name, path in inputs.outputs.items()]
    lines += [f"- {note}" for note in inputs.notes]
    return lines


def _sd(summary: dict[str, Any] | None) -> str:
    if not summary:
        return "-"
    return f"{summary['success_rate']:.0%} / {summary['detection_rate']:.0%} ({summary['episodes']})"


def _broke(run: RunData) -> str:
    if run.diverged is not None:
        return f"diverged at {run.diverged.get('step')}"
    if run.runaway is not None:
        return f"runaway at {run.runaway.get('step')} (Q {_g(run.runaway.get('q_mean'))})"
    return "no"


def _ratio(row: GridRow) -> str:
    return "-" if row.effect is None else f"{row.effect:.3g}x" + (" (effect)" if row.effect_seen else "")


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.0%}"


def _pts(x: float) -> str:
    return f"{100 * x:+.0f} pts"


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"
