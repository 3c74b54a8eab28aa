"""The exploration study's coverage maps: for each goal distance, where lambda_e = 0 and the best
lambda_e > 0 flew, read from their replay buffers (the same number of transitions each)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from flightuq.study.exploration import RunMeasures, StudyVerdicts
    from flightuq.study.exploration_figures import CoverageMap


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
    observations: dict[str, np.ndarray | None],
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
            obs, data = observations.get(m.key), scenarios.get(m.key)
            if obs is None or data is None:
                continue
            scenario = parse_run_scenario(data, m.key)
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
