"""A plain (non-editable) install finds the bundled scenarios and aircraft by name; the documented references
are the ones the code generates."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from flightuq.reference_tables import observation_reference, scenario_reference

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        pytest.fail(f"pip wheel failed: {build.stderr[-2000:]}")
    (whl,) = out.glob("flightuq-*.whl")
    return whl


def test_wheel_carries_scenarios_and_aircraft(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for scenario in (ROOT / "scenarios").glob("*.toml"):
        assert f"flightuq/_bundled/scenarios/{scenario.name}" in names
    aircraft = [p.relative_to(ROOT).as_posix() for p in (ROOT / "aircraft").rglob("*") if p.is_file()]
    assert aircraft, "aircraft/ holds the project's JSBSim systems"
    for rel in aircraft:
        assert f"flightuq/_bundled/{rel}" in names


def test_installed_package_loads_bundled_scenario_by_name(wheel, tmp_path):
    """Unpacked as pip would install it, away from the source tree, `scenario="paper"` still resolves."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import flightuq, gymnasium as gym; from flightuq.scenario import load_scenario; "
        "from flightuq.resources import bundled_dir; s = load_scenario('paper'); "
        "env = gym.make('flightuq/HeadingKinematic-v0', scenario='paper'); env.reset(seed=0); "
        "print(flightuq.__file__); print(s.source); print(bundled_dir('aircraft'))"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    package, source, aircraft = out.stdout.split()
    assert package.startswith(str(site)) and source.startswith(str(site)) and aircraft.startswith(str(site))


def test_reference_tables_in_the_docs_match_the_code():
    reference = (ROOT / "docs" / "scenarios.md").read_text()
    assert scenario_reference() in reference
    assert observation_reference() in reference
