"""Runs flown once per session for the output, report and campaign tests."""

from pathlib import Path

import pytest

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny-20s.toml"


@pytest.fixture(scope="session")
def tiny_scenario():
    """20 s, IMU + GNSS + baro + filter, no camera (tests/data/tiny-20s.toml)."""
    from oins.scenarios.schema import load_scenario

    return load_scenario(TINY)


@pytest.fixture(scope="session")
def nav_run(tmp_path_factory, demo_scenario):
    """60 s of the demo without camera, terrain and radar altimeter: (run folder, metrics)."""
    from oins.scenarios.runner import fly

    sc = demo_scenario.model_copy(update={"camera": None, "terrain": None, "radar_altimeter": None})
    out = tmp_path_factory.mktemp("nav_run")
    return out, fly(sc, out, duration_s=60.0)


@pytest.fixture(scope="session")
def camera_run(tmp_path_factory, demo_scenario):
    """10 s of the whole demo (camera, front end, radar altimeter, filter): (run folder, metrics)."""
    from oins.scenarios.runner import fly

    out = tmp_path_factory.mktemp("camera_run")
    return out, fly(demo_scenario, out, duration_s=10.0)
