"""The built-in seed-male-spoofed and seed-male-wave scenarios: the first 40 minutes of seed-male with
one GNSS fault each, and the wave satellite tracked over the whole ramp."""

import dataclasses

import numpy as np
import pytest

from oins.scenarios.schema import builtin_names, load_scenario

SECTIONS = ("imu", "gnss", "baro", "radar_altimeter", "terrain", "camera", "vision", "filter")


@pytest.mark.parametrize("name", ["seed-male-spoofed", "seed-male-wave"])
def test_is_the_start_of_seed_male_with_one_fault(name):
    male, sc = load_scenario("seed-male"), load_scenario(name)
    assert name in builtin_names()
    assert sc.route.duration_s == 2400.0
    assert sc.route.model_copy(update={"duration_s": None}) == male.route
    for section in SECTIONS:
        assert getattr(sc, section) == getattr(male, section), section
    assert sc.seed == male.seed and "tests" in sc.description
    (f,) = sc.faults
    if name == "seed-male-spoofed":
        assert (f.kind, f.start_s, f.end_s) == ("gnss_spoofing", 900.0, None)
        assert np.linalg.norm(f.offset_rate_enu_mps) == pytest.approx(1.0) and f.offset_rate_enu_mps[2] == 0.0
    else:
        assert (f.kind, f.system, f.start_s, f.end_s, f.c0_m, f.c1_mps, f.c2_mps2) == (
            "gnss_wave", "GPS", 900.0, 1500.0, 0.0, 0.05, 0.0)


def test_wave_satellite_is_tracked_over_the_ramp():
    from oins.scenarios.trajectory import generate
    from oins.sensors.gnss import timescale
    from oins.sensors.gnss.almanac import load_almanacs
    from oins.sensors.gnss.receiver import ReceiverTruth, simulate
    from oins.sensors.gnss.stage import rng_streams

    sc = load_scenario("seed-male-wave")
    (f,) = sc.faults
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.2), duration_s=1560.0)
    epochs = np.arange(840.0, 1560.0 + 1e-9, 1.0)
    almanacs = load_almanacs(sc.gnss.almanac_paths(), reference=sc.route.start_time_utc)
    meas = simulate(sc.gnss, almanacs, ReceiverTruth.from_trajectory(truth, epochs),
                    timescale.utc_to_gps_seconds(sc.route.start_time_utc), rng_streams(sc.seed), sc.faults, 2400.0)
    (j,) = np.flatnonzero((meas.system == 1) & (meas.prn == f.prn))
    assert meas.tracked[:, j].all()
    on = (epochs >= f.start_s) & (epochs < f.end_s)
    np.testing.assert_allclose(meas.errors["fault"][on, j], f.c1_mps * (epochs[on] - f.start_s), atol=1e-9)
