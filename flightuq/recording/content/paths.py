"""Entity paths of flightuq recordings: the drawings write them and the blueprints lay them out.
Per-episode entities end in an episode key ("ep0003", or "kinematic/ep0003" in compare runs) so one view
shows every episode of a run as its own line."""

from __future__ import annotations

import rerun as rr

MAP = "/map"  # GeoPoints / GeoLineStrings (lat, lon)
LOCAL = "/local"  # 2D view origin; LOCAL_ENU holds (east_m, north_m) and is flipped so north is up
LOCAL_ENU = "/local/enu"
SERIES = "/series"  # SERIES/<quantity>/<episode key>
CONTROLLER = "/controller"  # CONTROLLER/<episode key>: StateChange
EVENTS = "/events"  # EVENTS/<episode key>: TextLog (+ the event's values as extra components)
FIELDS = "/fields"  # FIELDS/<name>: the field as an image, north up
TRAIN = "/train"  # TRAIN/<group>/<metric>
DIVERGENCE = "/series/divergence_m"
TURBULENCE_ZONES = "turbulence"  # MAP/… and LOCAL_ENU/…: the scenario's turbulence zones
REWARD_TERMS = "/series/reward_terms"  # REWARD_TERMS/<term>/<episode key>

# Per-state quantities drawn as time series (`Episode` attributes, also the series names).
FLIGHT_SERIES = (
    "u_e",
    "u_a",
    "u_e_norm",
    "u_a_norm",
    "threshold",
    "p_d",
    "nearest_detector_m",
    "reward",
    "heading_deg",
    "drift_deg",
    "turbulence_level",
    "bank_deg",
    "action",
    "altitude_m",
    "airspeed_mps",
)

# Quantities drawn together with others in one view: their lines carry their own colour and name.
MIXED_VIEW_SERIES = frozenset({"u_e", "u_a", "u_e_norm", "u_a_norm", "threshold"})

# Training metrics are grouped into views by name.
TRAIN_GROUPS = {
    "u_e": "uncertainty",
    "u_a": "uncertainty",
    "lambda_e": "uncertainty",
    "alpha": "alpha",
    "success_rate": "success",
    "steps_per_s": "throughput",
}


def episode_key(index: int, label: str | None = None) -> str:
    key = f"ep{index:04d}"
    return f"{label}/{key}" if label else key


def train_group(metric: str) -> str:
    if metric in TRAIN_GROUPS:
        return TRAIN_GROUPS[metric]
    return "loss" if "loss" in metric else "other"


def on_map(layer: str, key: str) -> str:
    """An entity in the map view: an episode's (layer "tracks", "aircraft", "wind"; `key` its key) or a
    field's points (layer "fields"; `key` its name)."""
    return f"{MAP}/{layer}/{key}"


def on_local(layer: str, key: str) -> str:
    """An episode's entity in the local (east-north metres) view: layer "tracks", "aircraft" or "wind"."""
    return f"{LOCAL_ENU}/{layer}/{key}"


def series(quantity: str, key: str) -> str:
    return f"{SERIES}/{quantity}/{key}"


def reward_term(term: str, key: str) -> str:
    return f"{REWARD_TERMS}/{rr.escape_entity_path_part(term)}/{key}"


def controller(key: str) -> str:
    return f"{CONTROLLER}/{key}"


def events(key: str) -> str:
    return f"{EVENTS}/{key}"


def field_image(name: str) -> str:
    return f"{FIELDS}/{name}"


def train_metric(metric: str) -> str:
    return f"{TRAIN}/{train_group(metric)}/{metric}"
