"""The study as one Rerun recording: Figure 1's series and Figure 3's fields through a `TrainingRecorder`
(study.rrd), and Figure 2's field and monitored flights through a `FlightRecorder` (study-deployment.rrd).
Both files carry the same recording id, so the viewer opens them as one recording. Only the recording
package's public API is used; without it (rerun-sdk not installed) the recording is skipped and says why,
never the report."""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import closing
from pathlib import Path
from typing import Any

from flightuq.study.data import FieldSnapshot, StudyData
from flightuq.study.findings import agent_label

TRAIN_FILE, FLIGHT_FILE = "study.rrd", "study-deployment.rrd"
SERIES = ("u_e", "lambda_e", "u_a", "q_mean")


def record_study(
    study: StudyData,
    out: Path,
    recording_id: str,
    *,
    aleatoric: FieldSnapshot | None = None,
    episodes: Sequence[Any] = (),
) -> tuple[list[Path], str]:
    """(files written, "" or why not) — see the module docstring."""
    try:
        import flightuq.recording  # noqa: F401  (needs rerun-sdk, optional to the report)
    except ImportError as e:
        return [], f"{type(e).__name__}: {e}".splitlines()[0]
    return _record(study, out, recording_id, aleatoric, episodes), ""


def _record(
    study: StudyData, out: Path, recording_id: str, aleatoric: FieldSnapshot | None, episodes: Sequence[Any]
) -> list[Path]:
    from flightuq.recording import FlightRecorder, TrainingRecorder
    from flightuq.scenario import parse_scenario

    scenario = next((parse_scenario(r.scenario) for r in study.runs if r.scenario), None)
    written = [out / TRAIN_FILE]
    with closing(TrainingRecorder(written[0], recording_id=recording_id, scenario=scenario)) as rec:
        for lam, by_seed in study.agents().items():
            for seed, run in by_seed.items():
                name = f"{agent_label(lam).replace('+', '')}_seed{seed}"  # "+" is escaped in entity paths
                for record in run.metrics:
                    values = {f"{m}_{name}": record.get(m) for m in SERIES}
                    rec.log_metrics(int(record["step"]), values)
                for step, snap in sorted(run.fields.items()):
                    rec.log_field(f"u_e_{name}", snap.lat_deg, snap.lon_deg, snap.u_e, train_step=step)
    if aleatoric is None and not episodes:
        return written
    written.append(out / FLIGHT_FILE)
    with closing(FlightRecorder(written[1], recording_id=recording_id, scenario=scenario)) as rec:
        if aleatoric is not None:
            rec.log_field("u_a", aleatoric.lat_deg, aleatoric.lon_deg, aleatoric.u_a)
        for k, episode in enumerate(episodes):
            rec.log_episode(k, episode, label="monitored")
    return written
