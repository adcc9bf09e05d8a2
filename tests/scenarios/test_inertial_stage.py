"""The ``inertial`` stage of ``oins fly``: imu.parquet, free_inertial.csv, metrics, reproducibility."""

import json

import numpy as np
import pytest

from oins import io
from oins.scenarios import runner
from oins.scenarios.runner import STAGES, fly
from oins.sensors.imu import IMU_COLUMNS


@pytest.fixture(autouse=True)
def _only_truth_and_inertial(monkeypatch):
    """Run just the stages under test (rendering and vision take tens of seconds)."""
    monkeypatch.setattr(runner, "STAGES", [s for s in STAGES if s[0] in ("truth", "baro", "inertial")])


def test_fly_demo_writes_imu_and_free_inertial(tmp_path, demo_scenario):
    names = [n for n, _ in STAGES]
    assert names.index("truth") < names.index("baro") < names.index("inertial")
    m = fly(demo_scenario, tmp_path / "a", duration_s=60.0)
    fi = m["free_inertial"]
    for k in ("horizontal_error_final_m", "horizontal_error_max_m", "velocity_error_final_mps"):
        assert np.isfinite(fi[k]) and fi[k] >= 0
    assert fi["horizontal_error_max_m"] >= fi["horizontal_error_final_m"] > 0
    on_disk = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert on_disk["free_inertial"] == fi
    cols, imu = io.read_table(tmp_path / "a" / "imu.parquet")
    assert tuple(cols) == IMU_COLUMNS and len(imu) == 6000
    fin = (tmp_path / "a" / "free_inertial.csv").read_text().splitlines()
    assert fin[0].startswith("t_s,lat_deg,lon_deg") and len(fin) == 602
    # same scenario + seed -> identical files; another seed -> other IMU errors
    fly(demo_scenario, tmp_path / "b", duration_s=60.0)
    assert (tmp_path / "a" / "imu.parquet").read_bytes() == (tmp_path / "b" / "imu.parquet").read_bytes()
    m3 = fly(demo_scenario, tmp_path / "c", duration_s=60.0, seed=99)
    assert m3["free_inertial"]["horizontal_error_final_m"] != fi["horizontal_error_final_m"]


def test_no_imu_section_skips_the_stage(tmp_path, demo_scenario):
    sc = demo_scenario.model_copy(update={"imu": None})
    m = fly(sc, tmp_path, duration_s=5.0)
    assert "free_inertial" not in m
    assert not (tmp_path / "imu.parquet").exists()


def test_ideal_grade_free_inertial_is_the_truth(tmp_path, demo_scenario):
    """Tier 3 round trip through the whole demo, its 90 deg turn included: ideal increments
    integrated by the strapdown stay within 1 mm of the truth. (With the roll rate stepped
    at each guidance tick the turn left 1.5 cm; what remains is the strapdown's own
    second-order velocity update in the turn, 2.5e-6 m/s at 100 Hz, falling as T^2.)"""
    from oins.sensors.imu_config import ImuSection

    sc = demo_scenario.model_copy(update={"imu": ImuSection(grade="ideal")})
    m = fly(sc, tmp_path)
    assert m["duration_s"] > 290.0  # past the turn (137.8 s to about 173 s) to the end
    assert m["free_inertial"]["horizontal_error_max_m"] < 1e-3


def test_bias_instability_does_not_lower_the_predicted_error(tmp_path):
    # the bias state was a Gauss-Markov one with P0 = the turn-on bias only: the turn-on bias
    # decayed with tau, and adding bias instability lowered the predicted sigma (2.68 km with,
    # 3.43 km without after 600 s; Monte Carlo RMS over 24 seeds 3.65 km with it)
    from oins.scenarios.schema import load_scenario

    sc = load_scenario("seed-male")
    sc = sc.model_copy(update={k: None for k in ("gnss", "filter", "camera", "terrain", "vision", "radar_altimeter")})
    quiet = sc.model_copy(update={"imu": sc.imu.model_copy(update={
        "accel_bias_instability_mg": (0.0, 0.0, 0.0), "gyro_bias_instability_deg_h": (0.0, 0.0, 0.0)})})
    with_gm = fly(sc, tmp_path / "a", duration_s=600.0)["free_inertial"]["predicted_horizontal_sigma_final_m"]
    without = fly(quiet, tmp_path / "b", duration_s=600.0)["free_inertial"]["predicted_horizontal_sigma_final_m"]
    assert without < with_gm < 1.1 * without  # the instability (0.3 deg/h, 0.1 mg) adds a little
