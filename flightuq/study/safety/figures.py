"""The safety study's figures (PNG, matplotlib Agg), drawn from `measures` only; every one states its n.

failure-differences.png     per shift, each arm's paired failure difference against the policy alone with
                            its 95 % CI (points left of 0: fewer failures)
risk-coverage-<shift>.png   failure rate against coverage (share of decisions the policy flew) per channel:
                            the threshold sweep, its random-switching controls, policy alone, baseline alone
auroc.png                   AUROC of each channel's score for "fails within k decisions", per shift
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flightuq.study.figures import pyplot, save_figure
from flightuq.study.safety.design import POLICY, SafetyDesign

PANELS_PER_ROW = 4
CHANNEL_COLOURS = {"epistemic": "tab:blue", "aleatoric": "tab:orange", "both": "tab:green"}


def draw_all(design: SafetyDesign, measures: dict[str, Any], out: Path) -> dict[str, Path]:
    drawn = {"Failure differences": failure_differences(measures, out / "failure-differences.png")}
    for name, shift in measures["shifts"].items():
        drawn[f"Risk-coverage: {name}"] = risk_coverage_figure(name, shift, out / f"risk-coverage-{name}.png")
    drawn["AUROC"] = auroc_figure(design, measures, out / "auroc.png")
    return drawn


def failure_differences(measures: dict[str, Any], out: Path) -> Path:
    plt = pyplot()
    shifts = measures["shifts"]
    columns = min(max(len(shifts), 1), PANELS_PER_ROW)
    rows = -(-max(len(shifts), 1) // columns)
    fig, axes = plt.subplots(
        rows,
        columns,
        figsize=(3.6 * columns, rows * (0.22 * _rows(shifts) + 1.6)),
        sharey=True,
        squeeze=False,
    )
    names = sorted({a for s in shifts.values() for a in s["arms"] if a != POLICY}, key=_arm_order)
    for ax in axes.flat[len(shifts) :]:
        ax.set_visible(False)
    for ax, (shift_name, shift) in zip(axes.flat, shifts.items(), strict=False):
        for i, arm in enumerate(names):
            d = shift["arms"].get(arm, {}).get("vs_policy")
            if not d:
                continue
            f = d["failure"]
            colour = "tab:red" if f["low"] > 0 else "tab:green" if f["high"] < 0 else "grey"
            ax.errorbar(
                100 * f["estimate"],
                i,
                xerr=[[100 * (f["estimate"] - f["low"])], [100 * (f["high"] - f["estimate"])]],
                fmt="o",
                color=colour,
                ms=3,
                capsize=2,
            )
        n = next((a["rates"]["episodes"] for a in shift["arms"].values()), 0)
        ax.axvline(0, color="black", lw=0.8)
        ax.set_title(f"{shift_name}\n(n = {n} starts per arm)", fontsize=8)
        ax.set_xlabel("failure rate − policy alone (pp)", fontsize=7)
        ax.tick_params(labelsize=6)
    for row in axes:
        row[0].set_yticks(range(len(names)), names, fontsize=6)
    axes[0][0].invert_yaxis()
    fig.subplots_adjust(hspace=0.45)
    fig.suptitle(
        "Paired failure-rate differences against the policy alone, 95 % hierarchical bootstrap CI", fontsize=9
    )
    return save_figure(fig, out)


def risk_coverage_figure(name: str, shift: dict[str, Any], out: Path) -> Path:
    plt = pyplot()
    rc = shift["risk_coverage"]
    channels = rc["channels"]
    fig, axes = plt.subplots(
        1, max(len(channels), 1), figsize=(4 * max(len(channels), 1), 3.4), sharey=True, squeeze=False
    )
    n = next((a["rates"]["episodes"] for a in shift["arms"].values()), 0)
    for ax, (channel, points) in zip(axes[0], channels.items(), strict=False):
        for key, style, label in (
            ("monitor", "-o", "monitor (threshold sweep)"),
            ("random", "--s", "random switching"),
        ):
            pts = sorted(points[key], key=lambda p: p["coverage"])
            if pts:
                ax.plot(
                    [p["coverage"] for p in pts],
                    [100 * p["failure"] for p in pts],
                    style,
                    color=CHANNEL_COLOURS.get(channel, "black") if key == "monitor" else "grey",
                    label=label,
                    ms=4,
                )
                for p in pts:
                    if key == "monitor" and p["threshold"] is not None:
                        ax.annotate(f"z={p['threshold']:g}", (p["coverage"], 100 * p["failure"]), fontsize=6)
        for key, marker, label in (("policy", "*", "policy alone"), ("baseline", "D", "baseline alone")):
            if rc.get(key):
                ax.plot(
                    rc[key]["coverage"], 100 * rc[key]["failure"], marker, color="black", label=label, ms=7
                )
        ax.set_title(f"{name}: {channel} (n = {n} per point)", fontsize=8)
        ax.set_xlabel("coverage: share of decisions flown by the policy", fontsize=7)
        ax.set_xlim(-0.05, 1.05)
        ax.tick_params(labelsize=6)
    axes[0][0].set_ylabel("failure rate (%)", fontsize=7)
    axes[0][0].legend(fontsize=6)
    return save_figure(fig, out)


def auroc_figure(design: SafetyDesign, measures: dict[str, Any], out: Path) -> Path:
    plt = pyplot()
    shifts = measures["shifts"]
    fig, axes = plt.subplots(
        1, len(design.horizons), figsize=(5 * len(design.horizons), 3.5), sharey=True, squeeze=False
    )
    names = list(shifts)
    for ax, k in zip(axes[0], design.horizons, strict=True):
        for j, channel in enumerate(CHANNEL_COLOURS):
            xs, ys, lo, hi = [], [], [], []
            for i, name in enumerate(names):
                a = shifts[name]["auroc"].get(channel, {}).get(str(k), {}).get("auroc")
                if a:
                    xs.append(i + 0.2 * (j - 1))
                    ys.append(a["estimate"])
                    lo.append(a["estimate"] - a["low"])
                    hi.append(a["high"] - a["estimate"])
            if xs:
                ax.errorbar(
                    xs,
                    ys,
                    yerr=[lo, hi],
                    fmt="o",
                    ms=3,
                    capsize=2,
                    color=CHANNEL_COLOURS[channel],
                    label=channel,
                )
        ax.axhline(0.5, color="black", lw=0.8)
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=6)
        ax.set_title(f"AUROC for 'fails within {k} decisions' (policy-alone decisions)", fontsize=8)
        ax.tick_params(labelsize=6)
    decisions = [
        shifts[n]["auroc"].get("both", {}).get(str(design.horizons[0]), {}).get("decisions", 0) for n in names
    ]
    axes[0][0].set_ylabel(
        f"AUROC (n = {min(decisions, default=0)}–{max(decisions, default=0)} decisions per shift)", fontsize=7
    )
    axes[0][0].legend(fontsize=6)
    return save_figure(fig, out)


def _rows(shifts: dict[str, Any]) -> int:
    return max((len(s["arms"]) for s in shifts.values()), default=1)


def _arm_order(name: str) -> tuple[int, str]:
    order = ("baseline", "monitor", "random", "conformal")
    return next((i for i, p in enumerate(order) if name.startswith(p)), len(order)), name
