"""The built-in seed-male and seed-male-jammed scenarios: their sections, the 45-min span and the
total GNSS loss from minute 10 to minute 40."""

import dataclasses

import numpy as np
import pytest

from oins.scenarios.schema import builtin_names, load_scenario


def test_seed_male_has_every_subsystem():
    sc = load_scenario("seed-male")
    for section in ("imu", "gnss", "baro", "radar_altimeter", "terrain", "camera", "vision", "filter"):
        assert getattr(sc, section) is not None, section
    assert (sc.camera.width_px, sc.camera.height_px, sc.camera.frame_rate_hz) == (640, 480, 2.0)
    assert sc.route.duration_s is None and not sc.faults
    assert "camera" in sc.description and "filter" in sc.description and "--set imu.grade" in sc.description


def test_seed_male_jammed_is_the_start_of_seed_male_with_a_jammer():
    male, jam = load_scenario("seed-male"), load_scenario("seed-male-jammed")
    assert "seed-male-jammed" in builtin_names()
    assert jam.route.duration_s == 2700.0
    assert jam.route.model_copy(update={"duration_s": None}) == male.route
    for section in ("imu", "gnss", "baro", "radar_altimeter", "terrain", "camera", "vision", "filter"):
        assert getattr(jam, section) == getattr(male, section), section
    assert jam.seed == male.seed  # the same terrain: frames shared with seed-male through the cache
    (f,) = jam.faults
    assert (f.kind, f.start_s, f.end_s, f.js_start_db, f.js_end_db) == ("gnss_jamming", 600.0, 2400.0, 60.0, 60.0)
    assert "minute 10 to minute 40" in jam.description


@pytest.mark.parametrize("grade", ["ideal", "navigation", "tactical", "mems"])
def test_each_imu_grade_is_one_override(grade):
    assert load_scenario("seed-male-jammed", [f"imu.grade={grade}"]).imu.grade == grade


def test_seed_male_jammed_loses_every_satellite_from_600_to_2400_s():
    """Every satellite in view loses lock at 600 s (no ramp) and stays lost to 2400 s; all are
    tracked again once re-acquired (5 s after the jammer stops); the first turn (near 2210 s)
    falls inside the outage."""
    from oins.scenarios.trajectory import generate
    from oins.sensors.gnss import timescale
    from oins.sensors.gnss.almanac import load_almanacs
    from oins.sensors.gnss.receiver import ReceiverTruth, simulate
    from oins.sensors.gnss.stage import rng_streams

    sc = load_scenario("seed-male-jammed")
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.2))
    assert truth.t_s[-1] == pytest.approx(2700.0)
    turn = truth.t_s[np.abs(truth.roll_rad) > np.radians(0.5)]
    assert 600.0 < turn[0] and turn[-1] < 2400.0
    epochs = np.arange(0.0, 2700.0 + 1e-9, 1.0)
    almanacs = load_almanacs(sc.gnss.almanac_paths(), reference=sc.route.start_time_utc)
    meas = simulate(sc.gnss, almanacs, ReceiverTruth.from_trajectory(truth, epochs),
                    timescale.utc_to_gps_seconds(sc.route.start_time_utc), rng_streams(sc.seed), sc.faults, 2700.0)
    t = meas.t_s
    n_tracked = meas.tracked.sum(axis=1)
    assert n_tracked[(t >= 600.0) & (t <= 2400.0)].max() == 0
    before = t < 600.0
    assert n_tracked[before].min() >= 8
    # re-acquired: every satellite in view (and not behind the wing) since the jammer stopped
    # is tracked again after the re-acquisition time, and enough stay tracked to the end
    usable = meas.visible & ~((meas.flags & 2) > 0)
    off = (t >= 2400.0) & (t <= 2400.0 + sc.gnss.reacquisition_time_s)
    k = np.flatnonzero(off)[-1]
    assert usable[off].all(axis=0).sum() >= 8
    assert np.array_equal(meas.tracked[k], usable[off].all(axis=0))
    assert n_tracked[t >= t[k]].min() >= 8
