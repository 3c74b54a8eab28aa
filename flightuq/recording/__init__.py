"""Rerun recordings of flightuq runs. This package is the only one that talks to Rerun; the rest of
flightuq calls it:

    with FlightRecorder(run_dir / "episodes.rrd", recording_id=run_id, scenario=scenario) as rec:
        rec.log_episode(0, episode)  # a finished `flightuq.episodes.episode.Episode`
        with rec.episode(1) as ep:  # or state by state as it is flown
            for ...: ep.add_step(step=..., sim_time_s=..., lat_deg=..., ..., controller="policy")
            ep.finish(outcome)

`log_field` records an uncertainty field; `TrainingRecorder` training metrics and field snapshots
(`flightuq.recording.training_stream.TrainingStream` feeds it), `CompareRecorder` several backends side by side;
`repair` completes the `.partial.rrd` a killed run leaves (`flightuq recording repair`).

`content` holds what is drawn (each call becomes a drawing: plain data that turns itself into row
batches), `transport` how it gets there (the stream and its atomic file, a child process that draws off
the caller's path, live viewers). Flight recorders draw in a child process when a core is free for it
(`offload=True|False` or FLIGHTUQ_RECORDER_PROCESS=on|off force it).
"""

from flightuq.recording.flight_recorder import CompareRecorder, FlightRecorder
from flightuq.recording.training_recorder import TrainingRecorder
from flightuq.recording.transport.files import has_footer, partial_path, repair, verify
from flightuq.recording.transport.placement import OFFLOAD_ENV
from flightuq.recording.transport.viewers import DEFAULT_CONNECT_URL, check_connect_url

__all__ = [
    "DEFAULT_CONNECT_URL",
    "OFFLOAD_ENV",
    "CompareRecorder",
    "FlightRecorder",
    "TrainingRecorder",
    "check_connect_url",
    "has_footer",
    "partial_path",
    "repair",
    "verify",
]
