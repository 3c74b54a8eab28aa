"""`flightuq train --record`: the metrics of metrics.jsonl and u_e/u_a field snapshots, read back."""

from __future__ import annotations

import json

import numpy as np
from support.readback import Recording

from flightuq.cli import main


def test_train_record_holds_the_metrics_and_field_snapshots(tmp_path):
    out = tmp_path / "run"
    args = [
        "train",
        "--steps",
        "4000",
        "--ensemble",
        "3",
        "--hidden",
        "32",
        "32",
        "--learning-starts",
        "1000",
        "--log-every",
        "500",
        "--record",
        "--field-every",
        "2000",
        "--no-progress",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    logged = [(r["step"], r["u_e"]) for r in rows if r["u_e"] is not None]
    assert len(logged) >= 3
    rec = Recording(out / "training.rrd")
    steps, values = rec.scalars("/train/uncertainty/u_e", timeline="train_step")
    np.testing.assert_array_equal(steps, [s for s, _ in logged])
    np.testing.assert_allclose(values, [v for _, v in logged], rtol=1e-6)
    alpha_steps, _ = rec.scalars("/train/alpha/alpha", timeline="train_step")
    assert len(alpha_steps) == len(logged)  # entropy_coef is logged as α
    snapshots = rec.images("/fields/u_e", timeline="train_step")
    # A snapshot at the first logged step at or past each multiple of 2000 (steps that reset an aircraft
    # are not counted, so a logged step can be a few past its interval's end).
    log_steps = [r["step"] for r in rows]
    expected = [min(s for s in log_steps if s >= k) for k in (2000, 4000)]
    assert [int(s) for s in snapshots[0]] == expected
