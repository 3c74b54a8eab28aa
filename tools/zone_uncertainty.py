"""Does an agent's uncertainty field see a turbulence zone? u_a and u_e inside each zone against control discs.

Reads `field.npz` files written by `flightuq field RUN --scenario S` and prints, per file and zone, the
heading-averaged u_a and u_e averaged over the grid cells inside the zone and over two control discs of the same
radius at the same longitude, north and south of it (centres 2.2 radii away: clear of the zone, as far from the
goal line, no turbulence), and the ratio zone / control (docs/weather.md). The field must cover the control
discs: give `flightuq field` wide enough `--bounds`.

    python tools/zone_uncertainty.py SCENARIO FIELD.npz [FIELD.npz ...]
"""

from __future__ import annotations

import argparse

import numpy as np

from flightuq.episodes.fields import load_field
from flightuq.geodesy import forward, inverse
from flightuq.scenario import load_scenario

CONTROL_OFFSET = 2.2  # control disc centres, in zone radii from the zone's centre


def disc(lat: np.ndarray, lon: np.ndarray, centre: tuple[float, float], radius_m: float) -> np.ndarray:
    """Grid cells within `radius_m` (geodesic) of `centre`."""
    d, _ = inverse(lat.ravel(), lon.ravel(), np.full(lat.size, centre[0]), np.full(lat.size, centre[1]))
    return d.reshape(lat.shape) <= radius_m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("fields", nargs="+")
    args = ap.parse_args()
    zones = load_scenario(args.scenario).turbulence_zones
    print("| field | zone | u_a zone | u_a control | ratio | u_e zone | u_e control | ratio |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for path in args.fields:
        field, _, _ = load_field(path)
        lat, lon = np.meshgrid(field.lat_deg, field.lon_deg, indexing="ij")
        for k, zone in enumerate(zones):
            inside = disc(lat, lon, (zone.lat_deg, zone.lon_deg), zone.radius_m)
            control = np.zeros_like(inside)
            for azimuth in (0.0, 180.0):
                c_lat, c_lon, _ = forward(zone.lat_deg, zone.lon_deg, azimuth, CONTROL_OFFSET * zone.radius_m)
                control |= disc(lat, lon, (c_lat, c_lon), zone.radius_m)
            if not control.any() or not inside.any():
                raise SystemExit(
                    f"{path}: the field does not cover zone {k} and its control discs (--bounds)"
                )
            row = []
            for values in (field.u_a, field.u_e):
                a, b = float(values[inside].mean()), float(values[control].mean())
                row += [f"{a:.3g}", f"{b:.3g}", f"{a / b:.2f}"]
            print(f"| {path} | {k} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
