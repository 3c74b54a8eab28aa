"""Rerun recordings of flightuq runs. This package is the only one that logs to Rerun; the rest of
flightuq calls it:

    with FlightRecorder(run_dir / "episodes.rrd", recording_id=run_id, scenario=scenario) as rec:
        with rec.episode(0) as ep:
            for ...: ep.add_step(step=..., sim_time_s=..., lat_deg=..., ..., mode="policy")
            ep.finish(outcome)

`FlightRecorder.log_episode(k, EpisodeTrace(...))` records a finished episode in one go and `log_field`
an uncertainty field; `TrainingRecorder` logs training metrics and field snapshots, `CompareRecorder` two
backends side by side, `readback.Recording` reads any of them back. Entity paths: `paths`. Flight
recorders log in a child process, off the episode loop, when a core is free for it (to the file and to a
live viewer alike; `recorder.default_offload`; `offload=True|False` or FLIGHTUQ_RECORDER_PROCESS=on|off
force it).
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
