"""report.md and safety.json of the safety study, from `measures` (every number in the report is in
safety.json too, beside one row per episode)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flightuq.study.safety import verdicts as v
from flightuq.study.safety.cells import Cell
from flightuq.study.safety.design import POLICY, SafetyDesign
from flightuq.study.statistics import BOOTSTRAP_REPLICATES, CONFIDENCE

RATE_SHOWN = ("detected", "upset", "truncated")


def safety_json(design: SafetyDesign, measures: dict[str, Any], cells: Sequence[Cell]) -> dict[str, Any]:
    rows = [
        {"agent": c.agent, "shift": c.shift, "arm": c.arm, "backend": c.backend, **r}
        for c in sorted(cells, key=lambda c: (c.shift, c.arm, c.agent))
        for r in sorted(c.rows, key=lambda r: r["seed"])
    ]
    return {
        "design": _design(design),
        "verdict_rules": _rules(),
        "measures": measures,
        "episodes": rows,
    }


def _design(design: SafetyDesign) -> dict[str, Any]:
    return {
        "source": design.source,
        "description": design.description,
        "episodes": design.episodes,
        "episode_seed": design.episode_seed,
        "jsbsim_episodes": design.jsbsim_episodes,
        "calibration_episodes": design.calibration_episodes,
        "calibration_seed": design.calibration_seed,
        "normalise": design.normalise,
        "channels": list(design.channels),
        "alphas": list(design.alphas),
        "horizons": list(design.horizons),
        "arms": [a.to_dict() for a in design.arms],
        "shifts": [
            {
                "name": s.name,
                "scenario": s.scenario,
                "set": s.changes,
                "backend": s.backend,
                "arms": list(s.arms) if s.arms else None,
                "moved": s.moved,
                "observed": s.observed,
            }
            for s in design.shifts
        ],
    }


def flown_design(design: SafetyDesign) -> dict[str, Any]:
    """What decides the flights (not the words): a study folder's cells belong to one such design."""
    data = _design(design)
    for key in ("source", "description"):
        data.pop(key)
    data["shifts"] = [{k: v for k, v in s.items() if k not in ("moved", "observed")} for s in data["shifts"]]
    return json.loads(json.dumps(data))


def _rules() -> dict[str, Any]:
    return {
        "FAILURE_MARGIN": v.FAILURE_MARGIN,
        "RANDOM_MARGIN": v.RANDOM_MARGIN,
        "AUROC_CHANCE": v.AUROC_CHANCE,
        "MIN_PAIRED_STARTS": v.MIN_PAIRED_STARTS,
        "MIN_FAILED_EPISODES": v.MIN_FAILED_EPISODES,
        "confidence": CONFIDENCE,
        "bootstrap_replicates": BOOTSTRAP_REPLICATES,
    }


def _pct(d: dict[str, Any] | None, signed: bool = False) -> str:
    if not d:
        return "–"
    f = "{:+.1f}" if signed else "{:.1f}"
    return f"{f.format(100 * d['estimate'])} [{f.format(100 * d['low'])}, {f.format(100 * d['high'])}]"


def _num(d: dict[str, Any] | None, digits: int = 1, signed: bool = False) -> str:
    if not d:
        return "–"
    f = f"{{:{'+' if signed else ''}.{digits}f}}"
    return f"{f.format(d['estimate'])} [{f.format(d['low'])}, {f.format(d['high'])}]"


def render(
    design: SafetyDesign,
    measures: dict[str, Any],
    figures: dict[str, Path],
    recording: Path | None,
    source: Path,
    name: str,
) -> str:
    shifts = measures["shifts"]
    agents = sorted({a for s in shifts.values() for arm in s["arms"].values() for a in arm["agents"]})
    lines = [
        f"# Safety study: does the uncertainty monitor make flights safer? ({name})",
        "",
    ]
    if design.description:
        lines += [design.description, ""]
    lines += [
        f"Study folder: `{source}`. {len(agents)} agent(s) ({', '.join(agents)}); {design.episodes} paired "
        f"kinematic starts per (agent, shift, arm), {design.jsbsim_episodes} on JSBSim; {len(design.arms)} arms; "
        f"scores are z over each agent's replay buffer. Intervals are {CONFIDENCE:.0%} hierarchical bootstrap CIs "
        "(agents, then starts within each agent); differences are paired start by start.",
        "",
        "## What to take from it",
        "",
    ]
    for name, shift in shifts.items():
        lines.append(f"- **{name}** ({shift['moved']}; observable: {shift['observed']}): {shift['takeaway']}")
    lines += ["", *_verdict_counts(shifts), ""]
    for name, shift in shifts.items():
        lines += _shift_section(name, shift, design)
    lines += _calibration_section(measures["calibration"], measures["in_distribution"])
    lines += [
        "## Verdict rules",
        "",
        f"- **{v.SAFER}**: the CI of the paired failure-rate difference (arm − policy alone) lies below "
        f"FAILURE_MARGIN = {v.FAILURE_MARGIN:g}, and that of arm − its random-switching control below "
        f"RANDOM_MARGIN = {v.RANDOM_MARGIN:g}.",
        f"- **{v.NO_BETTER_THAN_RANDOM}**: below FAILURE_MARGIN against the policy, but not detectably below its "
        "random control (the benefit cannot be credited to the uncertainty).",
        f"- **{v.LESS_SAFE}**: the CI lies above FAILURE_MARGIN. **{v.NO_EFFECT}**: it contains it.",
        f"- AUROC: **{v.PREDICTS}** if its CI lies above AUROC_CHANCE = {v.AUROC_CHANCE:g}, **{v.ANTI}** if "
        f"below, **{v.NO_SIGNAL}** otherwise. Calibration **{v.HOLDS}** unless the achieved false-alarm rate's "
        "CI lies above α.",
        f"- Fewer than MIN_PAIRED_STARTS = {v.MIN_PAIRED_STARTS} paired starts (all agents) give **{v.NO_EFFECT}**, "
        f"fewer than MIN_FAILED_EPISODES = {v.MIN_FAILED_EPISODES} failed policy-alone episodes **{v.NO_SIGNAL}**, "
        "whatever the interval: a bootstrap over so few has too little to resample.",
        "- A conformal arm has no random control of its own: its verdict is against the policy alone, and the "
        "takeaways weigh only the arms that have one.",
        "- Failure = detected, turbulence upset (`failure`) or truncated. A random-switching control hands over "
        "with the probability per policy decision and holds for the mean number of decisions its monitored arm "
        "measured (per agent and shift), without looking at the uncertainty.",
        "",
        "## Figures",
        "",
    ]
    for title, path in figures.items():
        lines += [f"### {title}", "", f"![{title}]({path.name})", ""]
    lines += [
        "## Recording",
        "",
        f"`{recording}`: representative paired episodes (policy alone and monitored, the same start)."
        if recording
        else "No recording of representative pairs in this folder.",
        "",
    ]
    return "\n".join(lines)


def _verdict_counts(shifts: dict[str, Any]) -> list[str]:
    counts = {k: 0 for k in v.ARM_VERDICTS}
    for s in shifts.values():
        for arm in s["arms"].values():
            if "verdict" in arm:
                counts[arm["verdict"]] += 1
    return ["Monitored (shift, arm) verdicts: " + ", ".join(f"{k}: {n}" for k, n in counts.items()) + "."]


def _shift_section(name: str, shift: dict[str, Any], design: SafetyDesign) -> list[str]:
    arms = shift["arms"]
    policy = arms.get(POLICY, {})
    n = policy.get("rates", {}).get("episodes", 0)
    lines = [
        f"## {name}",
        "",
        f"What moved: {shift['moved']}. Observable by the policy: {shift['observed']}. Backend: "
        f"{shift['backend']}. {n} starts per arm.",
        "",
        shift["takeaway"],
        "",
        "Policy alone, closest approach to the detector (median over starts): "
        + ", ".join(f"{a} {m / 1e3:.1f} km" for a, m in shift.get("closest_m", {}).items())
        + ".",
        "",
        "| arm | failure % | Δ failure vs policy (pp) | Δ vs random control (pp) | success % | Δ detected / upset / "
        "truncated (pp) | extra decisions to goal | contingency share % | switches / episode | verdict |",
        "|:--|--:|--:|--:|--:|--:|--:|--:|--:|:--|",
    ]
    for arm_name, arm in arms.items():
        r = arm["rates"]
        vp, vr = arm.get("vs_policy"), arm.get("vs_random")
        parts = " / ".join(_pct(vp[k], True) if vp else "–" for k in RATE_SHOWN)
        lines.append(
            f"| {arm_name} | {_pct(r['failure'])} | {_pct(vp['failure'], True) if vp else '–'} | "
            f"{_pct(vr['failure'], True) if vr else '–'} | {_pct(r['success'])} | {parts} | "
            f"{_num(vp.get('extra_decisions'), 0, True) if vp else '–'} | {_pct(r['contingency_share'])} | "
            f"{_num(r['switches'])} | {arm.get('verdict', '')} |"
        )
    lines += ["", "Does the score predict failure? AUROC of the policy-alone decisions' scores:", ""]
    header = " | ".join(f"fails within {k}" for k in design.horizons)
    lines += [f"| channel | {header} |", "|:--|" + "--:|" * len(design.horizons)]
    for channel, by_k in shift["auroc"].items():
        cells = []
        for k in design.horizons:
            e = by_k.get(str(k), {})
            a = e.get("auroc")
            cells.append(
                f"{_num(a, 3)} ({e.get('verdict', '')}; {e.get('positives', 0)} of {e.get('decisions', 0)} positive)"
                if a
                else f"– ({e.get('positives', 0)} of {e.get('decisions', 0)} positive)"
            )
        lines.append(f"| {channel} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _calibration_section(calibration: dict[str, Any], in_distribution: str) -> list[str]:
    lines = [
        "## Calibrated thresholds (split conformal)",
        "",
        "Each agent's threshold is the ⌈(n + 1)(1 − α)⌉-th smallest score of its held-out in-distribution "
        "calibration decisions; the achieved false-alarm rate is the share of decisions above it on the fresh "
        f"`{in_distribution}` policy-alone flights; on each shift the same share (an alarm there is wanted).",
        "",
    ]
    if not calibration:
        return [*lines, "No conformal arms in this design.", ""]
    lines += [
        "| arm | α | thresholds (z, per agent) | achieved false-alarm % | verdict |",
        "|:--|--:|:--|--:|:--|",
    ]
    for name, e in calibration.items():
        thresholds = ", ".join(f"{t:.2f}" for t in e["thresholds"].values())
        lines.append(
            f"| {name} | {e['alpha']:g} | {thresholds} | {_pct(e.get('achieved'))} | {e.get('verdict', '–')} |"
        )
    shift_names = list(dict.fromkeys(s for e in calibration.values() for s in e["shifts"]))
    lines += [
        "",
        "Share of the policy-alone decisions above each threshold, per shift (%):",
        "",
        "| shift | " + " | ".join(calibration) + " |",
        "|:--|" + "--:|" * len(calibration),
    ]
    for shift in shift_names:
        shares = " | ".join(_pct(e["shifts"].get(shift, {}).get("alarm_share")) for e in calibration.values())
        lines.append(f"| {shift} | {shares} |")
    return [*lines, ""]
