"""Does an agent's uncertainty field see a turbulence zone? u_e and u_a inside each zone against a ring around it.

Reads `field.npz` files written by `flightuq field RUN --scenario S` and prints, per file, the heading-averaged
u_a and u_e averaged over the grid cells inside each of the scenario's turbulence zones, over a ring of the same
area just outside it (radius r to r·√2), and their ratio (docs/weather.md).

    python tools/zone_uncertainty.py SCENARIO FIELD.npz [FIELD.npz ...]
"""

from __future__ import annotations

import argparse

import numpy as np

from flightuq.episodes.fields import load_field
from flightuq.geodesy import inverse
from flightuq.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("fields", nargs="+")
    args = ap.parse_args()
    zones = load_scenario(args.scenario).turbulence_zones
    print("| field | zone | u_a inside | u_a ring | ratio | u_e inside | u_e ring | ratio |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for path in args.fields:
        field, _, _ = load_field(path)
        lat, lon = np.meshgrid(field.lat_deg, field.lon_deg, indexing="ij")
        for k, zone in enumerate(zones):
            d, _ = inverse(
                lat.ravel(), lon.ravel(), np.full(lat.size, zone.lat_deg), np.full(lat.size, zone.lon_deg)
            )
            d = d.reshape(lat.shape)
            inside, ring = d <= zone.radius_m, (d > zone.radius_m) & (d <= zone.radius_m * np.sqrt(2.0))
            row = []
            for values in (field.u_a, field.u_e):
                a, b = float(values[inside].mean()), float(values[ring].mean())
                row += [f"{a:.3g}", f"{b:.3g}", f"{a / b:.2f}"]
            print(f"| {path} | {k} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
