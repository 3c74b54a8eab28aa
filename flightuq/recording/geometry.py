"""Scene geometry for recordings: a local east/north frame in metres and geodesic circles and distances.

The local frame is an azimuthal equidistant projection (WGS84) centred on a reference point, so distances
from the reference are exact and the scene (a few hundred km) is drawn without map tiles.
"""

from __future__ import annotations

import numpy as np
import pyproj

_GEOD = pyproj.Geod(ellps="WGS84")


class LocalFrame:
    """East/north metres relative to (`ref_lat_deg`, `ref_lon_deg`)."""

    def __init__(self, ref_lat_deg: float, ref_lon_deg: float) -> None:
        self.ref_lat_deg = float(ref_lat_deg)
        self.ref_lon_deg = float(ref_lon_deg)
        crs = pyproj.CRS.from_proj4(
            f"+proj=aeqd +lat_0={self.ref_lat_deg} +lon_0={self.ref_lon_deg} +datum=WGS84 +units=m"
        )
        self._to_local = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self._to_geo = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def to_local(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        """(n, 2) array of (east_m, north_m)."""
        east, north = self._to_local.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.column_stack([np.atleast_1d(east), np.atleast_1d(north)])

    def to_geo(self, east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
        """(n, 2) array of (lat_deg, lon_deg)."""
        lon, lat = self._to_geo.transform(np.asarray(east_m, float), np.asarray(north_m, float))
        return np.column_stack([np.atleast_1d(lat), np.atleast_1d(lon)])


def geodesic_circle(lat_deg: float, lon_deg: float, radius_m: float, n: int = 121) -> np.ndarray:
    """(n, 2) closed ring of (lat, lon) points at geodesic distance `radius_m` around a point."""
    azimuths = np.linspace(0.0, 360.0, n)
    lon, lat, _ = _GEOD.fwd(np.full(n, lon_deg), np.full(n, lat_deg), azimuths, np.full(n, radius_m))
    return np.column_stack([lat, lon])


def geodesic_distance_m(lat1: np.ndarray, lon1: np.ndarray, lat2: np.ndarray, lon2: np.ndarray) -> np.ndarray:
    """Element-wise WGS84 geodesic distance in metres."""
    _, _, dist = _GEOD.inv(
        np.asarray(lon1, float), np.asarray(lat1, float), np.asarray(lon2, float), np.asarray(lat2, float)
    )
    return np.atleast_1d(np.asarray(dist, dtype=np.float64))
