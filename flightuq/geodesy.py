"""WGS84 geodesy for the task (pyproj's GeographicLib geodesics), for numpy arrays or plain floats.

Angles in degrees, distances in metres, azimuths clockwise from true north in [-180, 180).
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from pyproj import Geod

from flightuq.numeric import namespace

WGS84 = Geod(ellps="WGS84")
_A = WGS84.a  # semi-major axis (m)
_E2 = WGS84.es  # first eccentricity squared

T = TypeVar("T", np.ndarray, float)


def wrap_deg(angle: T) -> T:
    """Wrap angles to [-180, 180) (to within rounding at the ends).

    Written with floor rather than `%`: numpy's float modulo costs ~8x a floor on this hot path.
    """
    return angle - 360.0 * namespace(angle).floor((angle + 180.0) * (1.0 / 360.0))


def _fresh(*arrays: np.ndarray) -> list[np.ndarray]:
    """Private float64 copies that pyproj may overwrite (inplace=True skips its own buffer conversions)."""
    return [np.array(a, dtype=np.float64) for a in arrays]


def inverse(lat1: T, lon1: T, lat2: T, lon2: T) -> tuple[T, T]:
    """Geodesic distance (m) and forward azimuth (deg) from point 1 to point 2."""
    if isinstance(lat1, np.ndarray):
        az, _, dist = WGS84.inv(*_fresh(lon1, lat1, lon2, lat2), inplace=True)
    else:
        az, _, dist = WGS84.inv(lon1, lat1, lon2, lat2)
    return dist, az


def forward(lat: T, lon: T, azimuth_deg: T, distance_m: T) -> tuple[T, T, T]:
    """Point reached by following the geodesic from (lat, lon) at `azimuth_deg` for `distance_m`.

    Returns (lat, lon, azimuth at the end point): the heading of the geodesic on arrival, which differs from the
    start azimuth by the convergence of the meridians.
    """
    if isinstance(lat, np.ndarray):
        lon2, lat2, back_az = WGS84.fwd(*_fresh(lon, lat, azimuth_deg, distance_m), inplace=True)
    else:
        lon2, lat2, back_az = WGS84.fwd(lon, lat, azimuth_deg, distance_m)
    return lat2, lon2, wrap_deg(back_az + 180.0)


def parallel_arc_m(lat_deg: T, dlon_deg: T) -> T:
    """Length of the arc along a parallel at `lat_deg` spanning `dlon_deg` of longitude (signed, exact on WGS84).

    The parallel is a circle of radius N(φ)·cos φ, N the prime-vertical radius of curvature.
    """
    xp = namespace(lat_deg)
    phi = xp.radians(lat_deg)
    sin_phi = xp.sin(phi)
    radius = _A * xp.cos(phi) / xp.sqrt(1.0 - _E2 * sin_phi * sin_phi)
    return radius * xp.radians(dlon_deg)
