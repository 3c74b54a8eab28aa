"""Scene geometry for recordings: a local east/north frame in metres and geodesic circles and distances.

The local frame is an azimuthal equidistant projection (WGS84) centred on a reference point, so distances
from the reference are exact and the scene (a few hundred km) is drawn without map tiles.
"""

from __future__ import annotations

import numpy as np

from flightuq import geodesy


class LocalFrame:
    """East/north metres relative to (`ref_lat_deg`, `ref_lon_deg`): azimuthal equidistant on WGS84.

    A point at geodesic distance d and azimuth az from the reference is (d sin az, d cos az), which is what
    PROJ's ellipsoidal `+proj=aeqd` computes too; solving the geodesics directly costs nothing to set up,
    where building a pyproj Transformer for the projection took ~10 ms per recorder.
    """

    def __init__(self, ref_lat_deg: float, ref_lon_deg: float) -> None:
        self.ref_lat_deg = float(ref_lat_deg)
        self.ref_lon_deg = float(ref_lon_deg)

    def to_local(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        """(n, 2) array of (east_m, north_m)."""
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=np.float64))
        lon = np.atleast_1d(np.asarray(lon_deg, dtype=np.float64))
        dist, az = geodesy.inverse(
            np.full(lat.shape, self.ref_lat_deg), np.full(lat.shape, self.ref_lon_deg), lat, lon
        )
        az = np.radians(az)
        return np.column_stack([dist * np.sin(az), dist * np.cos(az)])

    def to_geo(self, east_m: np.ndarray, north_m: np.ndarray) -> np.ndarray:
        """(n, 2) array of (lat_deg, lon_deg)."""
        east = np.atleast_1d(np.asarray(east_m, dtype=np.float64))
        north = np.atleast_1d(np.asarray(north_m, dtype=np.float64))
        lat, lon, _ = geodesy.forward(
            np.full(east.shape, self.ref_lat_deg),
            np.full(east.shape, self.ref_lon_deg),
            np.degrees(np.arctan2(east, north)),
            np.hypot(east, north),
        )
        return np.column_stack([lat, lon])


def geodesic_circle(lat_deg: float, lon_deg: float, radius_m: float, n: int = 121) -> np.ndarray:
    """(n, 2) closed ring of (lat, lon) points at geodesic distance `radius_m` around a point."""
    azimuths = np.linspace(0.0, 360.0, n)
    lat, lon, _ = geodesy.forward(np.full(n, lat_deg), np.full(n, lon_deg), azimuths, np.full(n, radius_m))
    return np.column_stack([lat, lon])


def geodesic_distance_m(lat1: np.ndarray, lon1: np.ndarray, lat2: np.ndarray, lon2: np.ndarray) -> np.ndarray:
    """Element-wise WGS84 geodesic distance in metres."""
    points = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (lat1, lon1, lat2, lon2))
    dist, _ = geodesy.inverse(*points)
    return dist


def geodesic_arrow(
    lat_deg: float, lon_deg: float, tip_lat_deg: float, tip_lon_deg: float, head: float = 0.2
) -> list[np.ndarray]:
    """An arrow on the map as (lat, lon) line strips: the geodesic from a point to its tip, and a head of
    two barbs `head` times its length, 25° either side of the way back from the tip."""
    length, back = geodesy.inverse(
        np.array([tip_lat_deg]), np.array([tip_lon_deg]), np.array([lat_deg]), np.array([lon_deg])
    )
    barbs = back[0] + np.array([-25.0, 25.0])
    lat, lon, _ = geodesy.forward(
        np.full(2, tip_lat_deg), np.full(2, tip_lon_deg), barbs, np.full(2, head * length[0])
    )
    shaft = np.array([[lat_deg, lon_deg], [tip_lat_deg, tip_lon_deg]])
    return [shaft, np.array([[lat[0], lon[0]], [tip_lat_deg, tip_lon_deg], [lat[1], lon[1]]])]
