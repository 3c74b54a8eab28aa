"""An uncertainty field on a lat/lon grid: a colour-mapped image (north up) and coloured points on the map."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import rerun as rr

from flightuq.recording.content import colors, paths
from flightuq.recording.content.canvas import Canvas, time_index
from flightuq.recording.transport import columns as fast


@dataclass(frozen=True)
class Field:
    """`image` rows run north to south over `lat` (descending), columns west to east over `lon`; `index`
    the row's times (None: it holds for the whole run)."""

    name: str
    lat: np.ndarray
    lon: np.ndarray
    image: np.ndarray
    value_range: tuple[float, float]
    index: dict[str, pa.Array] | None

    @classmethod
    def on_grid(
        cls,
        name: str,
        lat_grid: np.ndarray,
        lon_grid: np.ndarray,
        values: np.ndarray,
        value_range: tuple[float, float] | None = None,
        **time: int | float | None,
    ) -> Field:
        """`values[i, j]` at (`lat_grid[i]`, `lon_grid[j]`), at the times given (`step`, `sim_time_s`,
        `train_step`). Raises ValueError, naming the field, when the shapes do not match."""
        lat = np.asarray(lat_grid, dtype=np.float64)
        lon = np.asarray(lon_grid, dtype=np.float64)
        vals = np.asarray(values, dtype=np.float64)
        if lat.ndim != 1 or lon.ndim != 1 or vals.shape != (len(lat), len(lon)):
            raise ValueError(
                f"field '{name}': values must have shape (len(lat_grid), len(lon_grid)) = "
                f"({len(lat)}, {len(lon)}) for 1-D grids, got {vals.shape}"
            )
        # An image's row 0 is drawn at the top: rows run north to south, columns west to east.
        rows = np.argsort(-lat, kind="stable")
        cols = np.argsort(lon, kind="stable")
        image = vals[rows][:, cols]
        finite = image[np.isfinite(image)]
        if value_range is not None:
            lo, hi = value_range
        else:
            lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if not hi > lo:  # a constant field still needs a non-empty colour range
            hi = lo + 1.0
        return cls(name, lat[rows], lon[cols], image, (lo, hi), time_index(**time))

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        lat, lon = self.lat, self.lon
        image = rr.DepthImage(
            self.image.astype(np.float32), colormap=colors.FIELD_COLORMAP, depth_range=self.value_range
        )
        bounds = rr.AnyValues(
            north_lat_deg=float(lat.max()),
            south_lat_deg=float(lat.min()),
            west_lon_deg=float(lon.min()),
            east_lon_deg=float(lon.max()),
        )
        grid_lat, grid_lon = np.meshgrid(lat, lon, indexing="ij")
        points = rr.GeoPoints(
            lat_lon=np.c_[grid_lat.ravel(), grid_lon.ravel()],
            colors=colors.colormap(self.image.ravel(), self.value_range),
            radii=rr.Radius.ui_points(4.0),
        )
        batch = fast.RowBatch(self.index)
        batch.add(paths.field_image(self.name), [*fast.as_row(image), *fast.as_row(bounds)])
        return [batch.add(paths.on_map("fields", self.name), fast.as_row(points))]
