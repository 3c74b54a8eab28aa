"""Two runs' heading-averaged uncertainty fields side by side on one colour scale, and their ratio.

    python tools/field_pair.py RUN_A RUN_B --scenario paper-storm --channel aleatoric --out pair.png
        [--bounds LAT0,LAT1,LON0,LON1] [--grid 120x120] [--headings 36] [--labels "still air" "storm"]

One logarithmic colour scale for both maps, clipped to the 2nd-98th percentiles of their values together (a
linear scale up to the detector's peak shows everything else as one colour), so the two compare by colour;
the third panel is log2(B / A) on a symmetric diverging scale (red: B higher). Each panel's title gives the
run, its training step and the field's median. Prints both fields' medians and the ratio's quantiles.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def fields(runs: list[Path], scenario_name: str, channel: str, bounds, grid, headings: int):  # type: ignore[no-untyped-def]
    """[(label, step, lat, lon, values)] of each run's heading-averaged `channel` on one grid."""
    import torch

    from flightuq.agent.trained import load_agent
    from flightuq.deployment.sources import AgentSource
    from flightuq.episodes.fields import policy_field, scenario_grid
    from flightuq.scenario import load_scenario

    torch.set_num_threads(1)
    scenario = load_scenario(scenario_name)
    if bounds is None:
        lat, lon = scenario_grid(scenario)
    else:
        lat = np.linspace(bounds[0], bounds[1], grid[0])
        lon = np.linspace(bounds[2], bounds[3], grid[1])
    out = []
    for run in runs:
        agent = load_agent(run, say=lambda _line: None)
        field = policy_field(AgentSource(agent), scenario, lat, lon, headings=headings)
        values = field.u_a if channel == "aleatoric" else field.u_e
        out.append((run.name, agent.step, field.lat_deg, field.lon_deg, np.asarray(values, np.float64)))
    return scenario, out


def draw_pair(scenario, maps, labels, channel: str, out: Path) -> Path:  # type: ignore[no-untyped-def]
    """The two maps on one log scale and log2 of their ratio (module docstring), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, TwoSlopeNorm

    from flightuq.figures.heatmap import save_png
    from flightuq.figures.overlays import draw_scenario

    values = np.concatenate([m[4][np.isfinite(m[4]) & (m[4] > 0)] for m in maps])
    low, high = (float(v) for v in np.percentile(values, [2, 98]))
    high = max(high, low * 1.01)
    ratio = np.log2(maps[1][4] / maps[0][4])
    span = float(np.nanpercentile(np.abs(ratio), 98)) or 1.0
    lat, lon = maps[0][2], maps[0][3]
    aspect = 1.0 / max(np.cos(np.radians(float(np.mean(lat)))), 0.05)
    tall = aspect * float(np.ptp(lat)) / max(float(np.ptp(lon)), 1e-9)
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 1.3 + 3.6 * tall), layout="constrained")
    mesh = None
    for ax, (name, step, lat, lon, v), label in zip(axes[:2], maps, labels, strict=True):
        mesh = ax.pcolormesh(
            lon, lat, np.where(v > 0, v, np.nan), norm=LogNorm(low, high, clip=True), shading="nearest"
        )
        draw_scenario(ax, scenario)
        ax.set_title(f"{label}: {name}, step {step:,} (median {np.nanmedian(v):.3g})", fontsize=8)
    fig.colorbar(
        mesh, ax=axes[:2].tolist(), shrink=0.85, label=f"u_{channel[0]} (log, 2nd-98th percentile of both)"
    )
    diff = axes[2].pcolormesh(
        maps[0][3], maps[0][2], ratio, norm=TwoSlopeNorm(0.0, -span, span), cmap="RdBu_r", shading="nearest"
    )
    draw_scenario(axes[2], scenario)
    axes[2].set_title(f"log2({labels[1]} / {labels[0]})", fontsize=8)
    fig.colorbar(diff, ax=axes[2], shrink=0.85, label="log2 ratio (red: right-hand agent higher)")
    for ax in axes:
        ax.set_aspect(aspect)
        ax.set_xlabel("longitude (°)")
        ax.set_ylabel("latitude (°)")
    fig.suptitle(
        f"heading-averaged {channel} uncertainty on {scenario.name}, one colour scale (n = 1 run each)"
    )
    return save_png(fig, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs=2, type=Path)
    parser.add_argument("--scenario", required=True)
    parser.add_argument("--channel", choices=("epistemic", "aleatoric"), default="aleatoric")
    parser.add_argument("--bounds", type=lambda s: [float(x) for x in s.split(",")])
    parser.add_argument("--grid", type=lambda s: [int(x) for x in s.lower().split("x")], default=[120, 120])
    parser.add_argument("--headings", type=int, default=36)
    parser.add_argument("--labels", nargs=2, default=None)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    scenario, maps = fields(args.runs, args.scenario, args.channel, args.bounds, args.grid, args.headings)
    labels = args.labels or [m[0] for m in maps]
    print(f"wrote {draw_pair(scenario, maps, labels, args.channel, args.out)}")
    ratio = maps[1][4] / maps[0][4]
    for (name, _, _, _, v), label in zip(maps, labels, strict=True):
        print(
            f"{label} ({name}): median {np.nanmedian(v):.4g}, 98th percentile {np.nanpercentile(v, 98):.4g}"
        )
    q = np.nanpercentile(ratio, [2, 50, 98])
    print(f"ratio {labels[1]} / {labels[0]}: 2nd {q[0]:.3g}, median {q[1]:.3g}, 98th {q[2]:.3g}")


if __name__ == "__main__":
    main()
