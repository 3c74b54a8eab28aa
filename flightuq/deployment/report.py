"""The deploy report: the same starts flown by the policy alone and behind the monitor, data and Markdown."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from flightuq.channels import POLICY
from flightuq.episodes.episode import Episode
from flightuq.episodes.summary import summarize


def flight_summary(episodes: Sequence[Episode]) -> dict[str, Any]:
    """`summarize` plus who decided how often and the switches."""
    by = Counter()
    for e in episodes:
        by.update(e.decisions_by_controller())
    decisions = sum(by.values())
    switches = [len(e.switch_events()) for e in episodes]
    return {
        **summarize(episodes),
        "decisions_by_controller": dict(sorted(by.items())),
        "contingency_fraction": (decisions - by.get(POLICY, 0)) / decisions if decisions else 0.0,
        "switches_per_episode": sum(switches) / len(episodes) if episodes else 0.0,
        "episodes_with_switch": sum(s > 0 for s in switches),
        # Whole loop (env step and controller) per decision: the monitor's cost in place.
        "wall_ms_per_decision": 1000 * sum(e.wall_s for e in episodes) / max(decisions, 1),
    }


def deployment_report(
    bare: Sequence[Episode], monitored: Sequence[Episode], header: dict[str, Any]
) -> dict[str, Any]:
    """Plain data for deploy.json: `header` (options, normalisation), both flights' summaries, per episode."""
    return {
        **header,
        "summary": {"policy_only": flight_summary(bare), "monitored": flight_summary(monitored)},
        "episodes_detail": [
            {"episode": b.index, "seed": b.seed, "policy_only": b.summary(), "monitored": m.summary()}
            for b, m in zip(bare, monitored, strict=True)
        ],
    }


def _km(m: float | None) -> str:
    return "-" if m is None else f"{m / 1000:.1f} km"


def markdown_report(report: dict[str, Any], switches_per_episode: int | None = None) -> str:
    """The per-episode table, the summary table and the switch events (every one, or the first
    `switches_per_episode` of each episode, for a console)."""
    lines = [
        "| episode | start heading | policy alone | monitored | decisions policy / contingency | switches "
        "| closest alone | closest monitored |",
        "|---:|---:|:--|:--|--:|--:|--:|--:|",
    ]
    for row in report["episodes_detail"]:
        b, m = row["policy_only"], row["monitored"]
        by = m["decisions_by_controller"]
        policy = by.get(POLICY, 0)
        lines.append(
            f"| {row['episode']} | {b['start_heading_deg']:7.1f}° | {b['outcome']} | {m['outcome']} | "
            f"{policy} / {m['decisions'] - policy} | {len(m['switches'])} | "
            f"{_km(b['closest_approach_m'])} | {_km(m['closest_approach_m'])} |"
        )
    lines += [
        "",
        "| flight | success | detected | truncated | mean decisions | under contingency | switches / episode "
        "| mean closest approach | min closest approach | wall ms / decision |",
        "|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for name, s in (
        ("policy alone", report["summary"]["policy_only"]),
        ("monitored", report["summary"]["monitored"]),
    ):
        lines.append(
            f"| {name} | {s['success_rate']:.0%} | {s['detection_rate']:.0%} | {s['truncation_rate']:.0%} | "
            f"{s['mean_decisions']:.0f} | {s['contingency_fraction']:.1%} | {s['switches_per_episode']:.2f} | "
            f"{_km(s['mean_closest_approach_m'])} | {_km(s['min_closest_approach_m'])} | "
            f"{s['wall_ms_per_decision']:.2f} |"
        )
    events = [(row["episode"], e) for row in report["episodes_detail"] for e in row["monitored"]["switches"]]
    lines += ["", f"Switches ({len(events)}):" if events else "No switches."]
    shown = [
        (episode, e)
        for row in report["episodes_detail"]
        for episode, e in [(row["episode"], e) for e in row["monitored"]["switches"][:switches_per_episode]]
    ]
    for episode, e in shown:
        lat, lon = e["lat_deg"], e["lon_deg"]
        where = "" if lat is None else f" at {lat:.3f}°, {lon:.3f}°"
        values = ", ".join(f"{k}={v:.3g}" for k, v in e["values"].items())
        lines.append(
            f"- episode {episode}, decision {e['step']} (t={e['sim_time_s']:.0f} s){where}: "
            f"{e['from']} -> {e['to']} ({values}) — {e['reason']}"
        )
    if len(shown) < len(events):
        lines.append(f"- ... {len(events) - len(shown)} more (every switch is in deploy.md and deploy.json)")
    return "\n".join(lines) + "\n"
