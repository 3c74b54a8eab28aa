"""Rerun recordings of flightuq runs. this package is the only one that logs to Rerun; the rest of
flightuq calls it:

    with FlightRecorder(run_dir / "episodes.rrd", recording_id=run_id, scenario=scenario) as rec:
        with rec.episode(0) as ep:
            for ...: ep.add_step(step=..., sim_time_s=..., lat_deg=..., ..., mode="policy")
            ep.finish(outcome)

`TrainingRecorder` logs training metrics and field snapshots, `CompareRecorder` two backends side by
side, `readback.Recording` reads any of them back.
"""

from flightuq.recording.flight import CompareRecorder, FlightRecorder
from flightuq.recording.recorder import DEFAULT_CONNECT_URL, check_connect_url, partial_path
from flightuq.recording.trace import EpisodeTrace, SwitchEvent
from flightuq.recording.training import TrainingRecorder

__all__ = [
    "DEFAULT_CONNECT_URL",
    "CompareRecorder",
    "EpisodeTrace",
    "FlightRecorder",
    "SwitchEvent",
    "TrainingRecorder",
    "check_connect_url",
    "partial_path",
]
