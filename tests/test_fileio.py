"""Atomic writes leave the old file intact when writing fails, and no temp files behind."""

from __future__ import annotations

import pytest

from flightuq.fileio import atomic_open, atomic_write


def test_atomic_write_replaces_and_failure_keeps_the_old_file(tmp_path):
    target = tmp_path / "report.json"
    atomic_write(target, "old")
    with pytest.raises(RuntimeError), atomic_open(target) as f:
        f.write(b"half of the new")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old"
    atomic_write(target, b"new")
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]
