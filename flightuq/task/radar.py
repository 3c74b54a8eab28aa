"""The weather radar: where the nearest turbulence zones and cells are, for the observation's radar columns.

For every aircraft, the zones (`[[turbulence_zones]]`, fixed) and the episode's cells (`[[turbulence_cells]]`,
drawn per episode) with turbulence in them (level > 0) are ranked by the geodesic distance to their edge
(distance to the centre minus the radius: negative inside, so the columns say how deep in the aircraft is,
and a large cell is near sooner than a small one at the same centre distance), and the nearest K are
reported: edge distance, azimuth to the centre and level / 7 (MIL-F-8785C's top level). Slots without a zone
are padded: edge distance one `distance_scale_m` (1.0 in the observation), no bearing (sin and cos 0: no unit
vector is (0, 0), so a padded slot cannot be mistaken for a zone) and severity 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightuq.dynamics.weather import Weather
from flightuq.geodesy import inverse
from flightuq.scenario import MAX_SEVERITY_LEVEL, Scenario


@dataclass(frozen=True)
class RadarReturn:
    """(K, n) arrays: edge distance (m), azimuth to the centre (deg), severity (level / 7), present (bool)."""

    edge_m: np.ndarray
    bearing_deg: np.ndarray
    severity: np.ndarray
    present: np.ndarray

    def take(self, start: int, stop: int) -> RadarReturn:
        return RadarReturn(*(a[:, start:stop] for a in self._arrays()))

    def repeat(self, times: int) -> RadarReturn:
        return RadarReturn(*(np.repeat(a, times, axis=1) for a in self._arrays()))

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return self.edge_m, self.bearing_deg, self.severity, self.present


class WeatherRadar:
    """Measures `RadarReturn`s for a scenario (built once; the fixed zones' arrays reused)."""

    def __init__(self, scenario: Scenario) -> None:
        self.k = scenario.observation.weather_zones
        self.pad_m = scenario.observation.distance_scale_m
        zones = [(z.lat_deg, z.lon_deg, z.radius_m, z.severity) for z in scenario.turbulence_zones]
        self._zones = np.array([z for z in zones if z[3] > 0], dtype=np.float64).reshape(-1, 4)
        self._weather = Weather(scenario) if scenario.turbulence_cells else None

    def measure(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, cells: np.ndarray | None = None
    ) -> RadarReturn:
        """The radar at positions (n,); `cells` the episode's (n, cells, 4), None: the nominal cells
        (`Weather.nominal_cells`: what an observation off an episode sees)."""
        n, k = lat_deg.shape[0], self.k
        parts = [np.broadcast_to(self._zones, (n, *self._zones.shape))]
        if self._weather is not None:
            parts.append(self._weather.nominal_cells(n) if cells is None else np.asarray(cells, np.float64))
        every = np.concatenate(parts, axis=1)  # (n, zones + cells, 4)
        z = every.shape[1]
        dist, azimuth = inverse(
            np.repeat(lat_deg, z), np.repeat(lon_deg, z), every[:, :, 0].ravel(), every[:, :, 1].ravel()
        )
        present = every[:, :, 3] > 0.0
        edge = np.where(present, dist.reshape(n, z) - every[:, :, 2], np.inf)
        # Nearest edge first; a stable sort, so ties keep the file's order (zones, then cells).
        order = np.argsort(edge, axis=1, kind="stable")[:, :k]
        rows = np.arange(n)[:, None]
        out_edge = np.full((n, k), self.pad_m)
        out_bearing = np.zeros((n, k))
        out_severity = np.zeros((n, k))
        out_present = np.zeros((n, k), dtype=bool)
        shown = order.shape[1]
        chosen = present[rows, order]
        out_present[:, :shown] = chosen
        out_edge[:, :shown] = np.where(chosen, edge[rows, order], self.pad_m)
        out_bearing[:, :shown] = np.where(chosen, azimuth.reshape(n, z)[rows, order], 0.0)
        out_severity[:, :shown] = np.where(chosen, every[:, :, 3][rows, order] / MAX_SEVERITY_LEVEL, 0.0)
        return RadarReturn(out_edge.T, out_bearing.T, out_severity.T, out_present.T)
