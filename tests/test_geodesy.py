"""Geodesy against pyproj and reference values."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Geod

from flightuq.geodesy import forward, inverse, parallel_arc_m, wrap_deg

GEOD = Geod(ellps="WGS84")


def test_one_degree_of_longitude_at_the_equator():
    dist, az = inverse(0.0, 0.0, 0.0, 1.0)
    assert dist == pytest.approx(111_319.49, abs=0.01)
    assert az == pytest.approx(90.0)
    assert parallel_arc_m(0.0, 1.0) == pytest.approx(111_319.49, abs=0.01)
    # At 60° a degree of longitude is N(φ)·cos φ·π/180 (WGS84: 55 800.00 m), shorter than half the equator's.
    assert parallel_arc_m(60.0, 1.0) == pytest.approx(55_800.00, abs=0.01)


def test_vectorised_equals_scalar_and_pyproj():
    rng = np.random.default_rng(3)
    lat, lon = rng.uniform(-60, 60, 50), rng.uniform(-170, 170, 50)
    lat2, lon2 = rng.uniform(-60, 60, 50), rng.uniform(-170, 170, 50)
    dist, az = inverse(lat, lon, lat2, lon2)
    ref_az, _, ref_dist = GEOD.inv(lon, lat, lon2, lat2)
    np.testing.assert_array_equal(dist, ref_dist)
    np.testing.assert_array_equal(az, ref_az)
    for k in range(5):
        d, a = inverse(float(lat[k]), float(lon[k]), float(lat2[k]), float(lon2[k]))
        assert (d, a) == (dist[k], az[k])


def test_forward_inverts_inverse_and_reports_arrival_heading():
    lat, lon, arrival = forward(0.0, 3.0, -90.0, 333_958.47)
    assert (lat, lon) == (pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-6))
    assert arrival == pytest.approx(-90.0)
    # Off the equator a geodesic's azimuth changes en route (meridian convergence): going east at 45°N
    # the arrival azimuth is larger than 90°, opposite to the azimuth from the end back to the start.
    lat2, lon2, arrival = forward(45.0, 0.0, 90.0, 500_000.0)
    az_back_to_start, _, _ = GEOD.inv(lon2, lat2, 0.0, 45.0)
    assert arrival == pytest.approx(wrap_deg(az_back_to_start + 180.0))
    assert arrival > 93.0


def test_wrap():
    np.testing.assert_array_equal(
        wrap_deg(np.array([180.0, -180.0, 190.0, -190.0, 360.0])), [-180.0, -180.0, -170.0, 170.0, 0.0]
    )
