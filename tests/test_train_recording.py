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
        "--field-steps",
        "2000,4000",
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
    # The trainer's own --field-steps snapshots, each at the step it was taken (the first at or past its
    # target: steps that reset an aircraft are not counted, so it can be a few past), none computed twice.
    taken = [int(np.load(out / "fields" / f"step-{k}.npz")["step"]) for k in (2000, 4000)]
    assert [int(s) for s in snapshots[0]] == taken and taken[0] >= 2000
    # drawn on the trainer's grid (--field-grid), not a grid of the recorder's own
    assert snapshots[1][0].shape == np.load(out / "fields" / "step-2000.npz")["u_e"].shape
