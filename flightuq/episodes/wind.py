"""The weather as reports and drawings show it: one line describing a scenario's weather, the wind's
label, and the wind arrow (from a point to where the wind alone carries the air in `ARROW_S`), shared by
the recordings and the PNG figures so both draw the same arrow. No Rerun, no matplotlib."""

from __future__ import annotations

import numpy as np

from flightuq.dynamics.weather import Weather, severity_name, wind_from, wind_towards
from flightuq.geodesy import forward
from flightuq.scenario import Scenario, TurbulenceZone

ARROW_S = 3600.0  # the arrow is the drift of one hour in the wind: 15 m/s draws 54 km


def _span(lo: float, hi: float, fmt: str, unit: str) -> str:
    return f"{lo:{fmt}}{unit}" if lo == hi else f"{lo:{fmt}}-{hi:{fmt}}{unit}"


def wind_label(speed_mps: tuple[float, float], from_deg: tuple[float, float]) -> str:
    """ "wind 15 m/s from 270°"; a randomised wind as its ranges ("wind 5-20 m/s from 180-300°")."""
    return f"wind {_span(*speed_mps, '.3g', ' m/s')} from {_span(*from_deg, '.0f', '°')}"


def episode_wind_label(north_mps: float, east_mps: float) -> str:
    """The label of one episode's wind (the vector it blows towards)."""
    speed, from_deg = wind_from(np.float64(north_mps), np.float64(east_mps))
    return wind_label((float(speed),) * 2, (float(from_deg),) * 2)


def zone_label(zone: TurbulenceZone) -> str:
    return f"{severity_name(zone.severity)} turbulence ({zone.radius_m / 1000:g} km)"


def describe_weather(scenario: Scenario) -> str:
    """One line: the wind (its ranges where randomised) and the turbulence, or "still air"."""
    weather = Weather(scenario)
    if weather.still_air:
        return "still air"
    parts = [wind_label(scenario.wind.speed_mps, scenario.wind.from_deg)] if weather.has_wind else []
    if weather.background_level:
        parts.append(f"{severity_name(weather.background_level)} turbulence everywhere")
    parts += [f"{zone_label(z)} around {z.lat_deg:g}°, {z.lon_deg:g}°" for z in weather.zones]
    return "; ".join(parts)


def scenario_wind_mps(scenario: Scenario) -> tuple[float, float] | None:
    """(north, east) m/s of the scenario's wind at the middle of its ranges; None without wind."""
    if not Weather(scenario).has_wind:
        return None
    north, east = wind_towards(np.float64(np.mean(scenario.wind.speed_mps)), np.mean(scenario.wind.from_deg))
    return float(north), float(east)


def arrow_tip(lat_deg: float, lon_deg: float, north_mps: float, east_mps: float) -> tuple[float, float]:
    """(lat, lon) where the wind (north, east) carries the air from (lat, lon) in `ARROW_S`: along the
    geodesic the wind blows towards."""
    azimuth = np.degrees(np.arctan2(east_mps, north_mps))
    lat, lon, _ = forward(
        np.array([lat_deg]),
        np.array([lon_deg]),
        np.array([azimuth]),
        np.array([np.hypot(north_mps, east_mps) * ARROW_S]),
    )
    return float(lat[0]), float(lon[0])
