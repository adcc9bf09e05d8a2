"""Faults: wave-structure errors and steps, jamming, spoofing; the gnss stage of ``oins fly``."""

import json

import numpy as np
import pytest

from oins import io
from oins.fusion import scoring
from oins.scenarios.schema import load_scenario, parse_scenario
from oins.sensors.gnss.config import GnssJammingFault, GnssSpoofingFault, GnssStepFault, GnssWaveFault
from oins.sensors.gnss.faults import jamming_js_db, satellite_fault, spoofing_offset
from oins.sensors.gnss.receiver import FLAG_FAULT, FLAG_SPOOFED
from oins.sensors.gnss.stage import GNSS_COLUMNS, SPP_COLUMNS, TRUTH_COLUMNS, rng_streams, simulate_scenario


def test_wave_and_step_closed_forms():
    f = [GnssWaveFault(kind="gnss_wave", prn=7, start_s=10.0, end_s=40.0, c0_m=2.0, c1_mps=0.3, c2_mps2=0.01),
         GnssStepFault(kind="gnss_step", prn=7, start_s=30.0, step_m=30.0),
         GnssStepFault(kind="gnss_step", prn=8, start_s=0.0, step_m=99.0)]
    t = np.array([0.0, 10.0, 20.0, 35.0, 40.0, 50.0])
    dpr, drate, on = satellite_fault(f, "GPS", 7, t)
    np.testing.assert_allclose(dpr, [0, 2.0, 2 + 3 + 1, 2 + 7.5 + 6.25 + 30, 30, 30])
    np.testing.assert_allclose(drate, [0, 0.3, 0.5, 0.8, 0, 0])
    assert on.tolist() == [False, True, True, True, True, True]
    assert not satellite_fault(f, "GLONASS", 7, t)[2].any()


def test_jamming_ramp_and_power_sum():
    j = GnssJammingFault(kind="gnss_jamming", start_s=10.0, end_s=50.0, ramp_end_s=30.0, js_start_db=10.0, js_end_db=30.0)
    js = jamming_js_db([j], np.array([0.0, 10.0, 20.0, 30.0, 45.0, 50.0]))
    assert np.isneginf(js[0]) and np.isneginf(js[-1])
    np.testing.assert_allclose(js[1:5], [10.0, 20.0, 30.0, 30.0])
    two = jamming_js_db([j, j], np.array([45.0]))
    assert two[0] == pytest.approx(30.0 + 10 * np.log10(2))


def test_tracking_hysteresis():
    from oins.sensors.gnss.receiver import track_states

    t = np.arange(12.0)
    cn0 = np.array([40, 30, 27, 30, 33, 33, 33, 33, 31, 33, 27, 45], dtype=float)[:, None]
    usable = np.ones((12, 1), dtype=bool)
    usable[11] = False
    st = track_states(usable, cn0, t, 28.0, 32.0, 2.0)[:, 0]
    # tracked until below 28; re-acquired after 2 s above 32 (epochs 4, 5, 6 -> at 6); kept at 31 (>= 28)
    assert st.tolist() == [True, True, False, False, False, False, True, True, True, True, False, False]


def test_spoofing_offset():
    s = GnssSpoofingFault(kind="gnss_spoofing", start_s=5.0, offset0_enu_m=(1.0, 0.0, 0.0), offset_rate_enu_mps=(2.0, 1.0, 0.0))
    off, rate, on = spoofing_offset([s], np.array([0.0, 5.0, 15.0]))
    np.testing.assert_allclose(off, [[0, 0, 0], [1, 0, 0], [21, 10, 0]])
    assert on.tolist() == [False, True, True] and rate[2].tolist() == [2.0, 1.0, 0.0]


def test_fault_validation_names_the_key():
    from oins.errors import ScenarioError

    base = {"name": "x", "route": {"ground_speed_kmh": 100.0, "waypoints": [
        {"lat_deg": 45.0, "lon_deg": 45.0, "h_m": 4000.0}, {"lat_deg": 45.1, "lon_deg": 45.0, "h_m": 4000.0}]}}
    with pytest.raises(ScenarioError, match=r"faults\[0\]"):
        parse_scenario(base | {"faults": [{"kind": "gnss_step", "prn": 3, "start_s": 10.0, "end_s": 5.0, "step_m": 1.0}]})
    with pytest.raises(ScenarioError, match="faults"):
        parse_scenario(base | {"faults": [{"kind": "gnss_laser", "start_s": 1.0}]})


@pytest.fixture(scope="module")
def jamming_run(demo_truth_coarse):
    sc = load_scenario("gnss-jamming")
    return sc, simulate_scenario(sc, demo_truth_coarse, rng_streams(sc.seed))


def test_jamming_loses_satellites_progressively(jamming_run):
    sc, (meas, track) = jamming_run
    j = sc.faults[0]
    n = meas.tracked.sum(axis=1)
    before = meas.t_s < j.start_s
    ramp = (meas.t_s >= j.start_s) & (meas.t_s <= j.ramp_end_s)
    full = (meas.t_s > j.ramp_end_s) & (meas.t_s < j.end_s)
    gap = (meas.t_s >= j.end_s) & (meas.t_s < j.end_s + sc.gnss.reacquisition_time_s)
    after = meas.t_s >= j.end_s + sc.gnss.reacquisition_time_s
    assert n[gap].max() == 0  # re-acquisition takes its time after the jammer stops
    assert n[before].min() >= 15
    nr = n[ramp]
    assert nr[0] >= 15 and nr[-1] == 0
    assert np.all(np.diff(nr) <= 1)  # never more than one satellite regained (rising satellites) per second
    counts = np.unique(nr)
    assert len(counts) >= 6  # lost one group after another, not all at once
    # weaker (lower) satellites drop first: at the half-way loss, the tracked ones are higher
    k = np.flatnonzero(ramp)[np.argmin(np.abs(nr - nr[0] / 2))]
    lost = meas.visible[k] & ~meas.tracked[k]
    assert meas.el_rad[k, lost].mean() < meas.el_rad[k, meas.tracked[k]].mean()
    # total loss: no pseudoranges at all, no fix
    assert n[full].max() == 0 and np.isnan(meas.pr_m[full]).all() and not track.valid[full].any()
    assert n[after].min() >= 15 and track.valid[after].all()


@pytest.fixture(scope="module")
def spoofing_run(demo_truth_coarse):
    sc = load_scenario("gnss-spoofing")
    return sc, simulate_scenario(sc, demo_truth_coarse, rng_streams(sc.seed))


def test_spoofing_pulls_spp_onto_the_false_trajectory(spoofing_run):
    sc, (meas, track) = spoofing_run
    s = [f for f in sc.faults if f.kind == "gnss_spoofing"][0]
    err = scoring.enu_errors(track.pos_m, meas.rx_pos_m, load_scenario("demo").route.spec().ellipsoid)
    on = meas.spoofed
    assert on.sum() > 200 and not on[meas.t_s < s.start_s].any()
    # SPP follows truth + offset within its nominal accuracy; the error against the truth grows at the rate
    d = err[on] - meas.spoof_offset_enu_m[on]
    assert np.percentile(np.hypot(d[:, 0], d[:, 1]), 95) < 9.0
    tau = meas.t_s[on] - s.start_s
    slope = np.polyfit(tau, err[on, 0], 1)[0]
    assert slope == pytest.approx(s.offset_rate_enu_mps[0], abs=0.05)
    # coherent counterfeit: RAIM sees nothing; flags mark the spoofed rows
    assert not track.fault_detected[on].any()
    assert np.all((meas.flags[on][meas.tracked[on]] & FLAG_SPOOFED) != 0)
    # the logged truth is the true antenna, not the false one
    assert np.all(np.hypot(err[~on & track.valid, 0], err[~on & track.valid, 1]) < 15.0)


def test_wave_fault_is_logged_with_its_truth(spoofing_run):
    sc, (meas, track) = spoofing_run
    w = [f for f in sc.faults if f.kind == "gnss_wave"][0]
    j = np.flatnonzero((meas.system == 1) & (meas.prn == w.prn))[0]
    on = (meas.t_s >= w.start_s) & (meas.t_s < w.end_s)
    tau = meas.t_s[on] - w.start_s
    np.testing.assert_allclose(meas.errors["fault"][on, j], w.c0_m + w.c1_mps * tau + w.c2_mps2 * tau**2)
    assert np.all((meas.flags[on, j] & FLAG_FAULT) != 0) and not (meas.flags[~on, j] & FLAG_FAULT).any()


def test_oins_fly_writes_gnss_files(tmp_path):
    from oins.scenarios.runner import fly

    m = fly(load_scenario("gnss-spoofing"), tmp_path, duration_s=80.0)
    g = m["gnss"]
    for key in ("mean_in_view_gps", "mean_in_view_glonass", "mean_pdop", "spp_horizontal_error_95_m",
                "spp_vertical_error_95_m", "spp_minus_false_trajectory_horizontal_95_m"):
        assert g[key] is not None
    assert g["faults"] == ["gnss_spoofing", "gnss_wave"]
    cols, data = io.read_table(tmp_path / "gnss")
    assert tuple(cols) == GNSS_COLUMNS
    assert set(np.unique(data[:, cols.index("system")])) == {1.0, 2.0}
    assert np.all(data[:, cols.index("gps_week")] == 2018)  # week 2018 began on Sunday 9 Sep 2018
    tow = data[:, cols.index("gps_tow_s")]
    assert tow[0] == pytest.approx(4 * 86400 + 8 * 3600 + 18)
    tc, td = io.read_csv(tmp_path / "gnss_truth.csv")
    assert tuple(tc) == TRUTH_COLUMNS
    # the logged truth is the true antenna (from truth.csv), and the spoofer's offset grows at its rate
    from oins import earth

    hc, hd = io.read_csv(tmp_path / "truth.csv")
    row = {t: i for i, t in enumerate(np.round(hd[:, 0], 6))}
    idx = [row[round(t, 6)] for t in td[:, 0]]
    x, y, z = earth.geodetic_to_ecef(np.radians(hd[idx, 1]), np.radians(hd[idx, 2]), hd[idx, 3], earth.WGS84)
    np.testing.assert_allclose(td[:, 1:4], np.stack([x, y, z], -1), atol=1e-3)
    t = td[:, 0]
    np.testing.assert_allclose(td[:, tc.index("spoof_e_m")], np.where(t >= 60.0, 5.0 * (t - 60.0), 0.0), atol=1e-6)
    assert tuple(io.read_csv(tmp_path / "spp.csv")[0]) == SPP_COLUMNS
    assert json.loads((tmp_path / "metrics.json").read_text())["gnss"]["epochs"] == 81


def test_old_user_almanac_warns(demo_truth_coarse, caplog):
    from oins.sensors.gnss.almanac import data_path

    sc = load_scenario("demo")
    sc = sc.model_copy(update={"gnss": sc.gnss.model_copy(update={"almanac": str(data_path("yuma_gps_week2086_2020-01-01_maast.alm"))})})
    with caplog.at_level("WARNING"):
        meas, _ = simulate_scenario(sc, demo_truth_coarse.slice(0, 101), rng_streams(1), epoch_step_s=5.0)
    assert "days from the scenario start" in caplog.text
    assert meas.count_tracked("GPS").min() >= 4


def test_gnss_csv_truth_components_close_the_pseudorange(tmp_path):
    # pr = |sat - rx| + clock bias + ISB - sat_clock + the truth_* components, to the CSV's rounding
    # (the signal-in-space error was missing from the gnss log: up to ~1 m per satellite unexplained)
    from oins.scenarios.runner import fly

    fly(load_scenario("gnss-spoofing"), tmp_path, duration_s=30.0)  # the wave fault on GPS 5 from 20 s
    cols, g = io.read_table(tmp_path / "gnss")
    tc, t = io.read_csv(tmp_path / "gnss_truth.csv")
    c = {n: g[:, i] for i, n in enumerate(cols)}
    row = {v: i for i, v in enumerate(np.round(t[:, 0], 6))}
    k = np.array([row[v] for v in np.round(c["t_s"], 6)])
    rx = t[k][:, [tc.index("rx_x_m"), tc.index("rx_y_m"), tc.index("rx_z_m")]]
    rho = np.linalg.norm(np.column_stack([c["sat_x_m"], c["sat_y_m"], c["sat_z_m"]]) - rx, axis=1)
    isb = np.where(c["system"] == 2, t[k, tc.index("glonass_isb_m")], 0.0)
    model = rho + t[k, tc.index("clock_bias_m")] + isb - c["sat_clock_m"] + sum(
        c[n] for n in cols if n.startswith("truth_"))
    assert np.abs(c["pr_m"] - model).max() < 0.01


def test_jamming_ramp_needs_its_end():
    # without ramp_end_s / end_s the ramp ran to the end of the *run*: J/S at 80 s was 30 dB with
    # --duration 100 and 15.7 dB with --duration 200
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="ramp_end_s or end_s"):
        GnssJammingFault(kind="gnss_jamming", start_s=60.0, js_start_db=10.0, js_end_db=50.0)
    GnssJammingFault(kind="gnss_jamming", start_s=60.0, js_start_db=40.0, js_end_db=40.0)  # constant: fine
    GnssJammingFault(kind="gnss_jamming", start_s=60.0, ramp_end_s=200.0)
