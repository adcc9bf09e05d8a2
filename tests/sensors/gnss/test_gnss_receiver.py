"""Receiver model: visibility, SPP accuracy on seed-male, error magnitudes, geometry, clock, faults."""

import datetime as dt
import math

import numpy as np
import pytest

from oins import earth
from oins.fusion import scoring
from oins.sensors.gnss import C_MPS, clock, iono, signal, timescale, tropo
from oins.sensors.gnss.almanac import default_almanacs
from oins.sensors.gnss.config import Gnss
from oins.sensors.gnss.receiver import (FLAG_AIRFRAME_MASKED, FLAG_TRACKED, ReceiverTruth, simulate)
from oins.sensors.gnss.stage import rng_streams, simulate_scenario

T0 = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, 8, tzinfo=dt.timezone.utc))
#: a configuration without any error source except a tiny code noise
QUIET = dict(iono_day_zenith_m=0.0, iono_night_zenith_m=0.0, iono_residual=0.0, tropo_residual=0.0,
             multipath_zenith_m=0.0, multipath_low_m=0.0, sis_sigma_m=0.0, dll_bandwidth_hz=1e-12,
             fll_bandwidth_hz=1e-12, clock_bias0_s=1e-4, clock_drift0_sps=1e-7)


def _static_truth(n=5, step=1.0, roll=0.0, heading=0.0, lat=45.0, lon=45.0, h=4000.0, ell=earth.WGS84):
    t = np.arange(n) * step
    from oins.rotations import C_nb_from_euler

    C = np.broadcast_to(C_nb_from_euler(roll, 0.0, heading), (n, 3, 3)).copy()
    return ReceiverTruth(t, np.full(n, math.radians(lat)), np.full(n, math.radians(lon)), np.full(n, h),
                         np.zeros((n, 3)), C, ell)


def test_seed_male_satellites_in_view(gnss_seed_male_run):
    _, _, meas, _ = gnss_seed_male_run
    gps = meas.count_tracked("GPS")
    glo = meas.count_tracked("GLONASS")
    assert 8 <= np.median(gps) <= 12 and 6 <= np.median(glo) <= 10
    assert np.mean((gps >= 8) & (gps <= 12)) > 0.9
    assert np.mean((glo >= 6) & (glo <= 10)) > 0.9


def test_seed_male_spp_meets_sps(gnss_seed_male_run):
    sc, truth, meas, track = gnss_seed_male_run
    assert track.valid.all()
    err = scoring.enu_errors(track.pos_m, meas.rx_pos_m, truth.ellipsoid)
    h95 = np.percentile(np.hypot(err[:, 0], err[:, 1]), 95)
    v95 = np.percentile(np.abs(err[:, 2]), 95)
    assert h95 <= 9.0 and v95 <= 15.0
    assert 0.8 < np.nanmean(track.pdop) < 3.0


def test_error_magnitudes_match_the_seed(gnss_seed_male_run):
    _, _, meas, _ = gnss_seed_male_run
    tr = meas.tracked
    e = meas.errors
    # residuals after the receiver's models: ~25 % (iono) and ~10 % (tropo) of the delay
    ri = np.sqrt(np.mean(e["iono_residual"][tr] ** 2) / np.mean(e["iono"][tr] ** 2))
    rt = np.sqrt(np.mean(e["tropo_residual"][tr] ** 2) / np.mean(e["tropo"][tr] ** 2))
    assert 0.15 < ri < 0.35 and 0.05 < rt < 0.15
    # total error of the corrected pseudoranges is consistent with the receiver's own covariance
    k = 50
    cols = np.flatnonzero(tr[k])
    geo = np.linalg.norm(meas.sat_pos_m[k, cols] - meas.rx_pos_m[k], axis=1)
    isb = np.where(meas.system[cols] == 2, meas.isb_m, 0.0)
    res = meas.pr_corrected_m[k, cols] - geo - meas.clock_bias_m[k] - isb
    sig = np.sqrt(np.diag(meas.covariance(k, cols)))
    assert np.all(np.abs(res) < 6 * sig)


def test_tropo_and_iono_closed_forms():
    # Saastamoinen at sea level, 45 deg, by hand: hydrostatic 0.0022768 * 1013.25 = 2.307 m; wet
    # 0.002277 (1255 / 288.15 + 0.05) e with e = 0.5 * 6.108 exp((17.15 * 288.15 - 4684) / 249.7) = 8.58 hPa
    # -> 0.086 m. Seed: 2 m at zenith to 25 m at 5 deg
    z0 = tropo.zenith_delay_m(math.radians(45.0), 0.0)
    assert z0 == pytest.approx(2.307 + 0.086, abs=0.002)
    assert 20.0 < z0 * tropo.mapping(math.radians(5.0)) < 27.0
    assert tropo.mapping(math.pi / 2) == pytest.approx(1.0, abs=1e-3)
    ion = iono.KlobucharIono(3.0, 15.0)
    assert ion.zenith_delay_m(50400.0) == pytest.approx(15.0)
    assert ion.zenith_delay_m(2 * 3600.0) == pytest.approx(3.0)
    assert ion.obliquity(math.pi / 2) == pytest.approx(1.0 + 16 * 0.03**3)
    assert 2.9 < ion.obliquity(math.radians(5.0)) < 3.1
    # GLONASS L1 channel k: delay scales with 1/f^2
    assert ion.delay_m(T0, 0.8, 0.8, 1.0, 0.0, iono.glonass_l1_hz(0)) == pytest.approx(
        ion.delay_m(T0, 0.8, 0.8, 1.0, 0.0) * (1575.42 / 1602.0) ** 2)


def test_code_noise_and_jamming_closed_forms():
    # DLL noise at 45 dB-Hz, B_L 0.5 Hz, d 0.5: sqrt(0.25 / (2 * 10^4.5) * (1 + 2 / (0.02 * 10^4.5 * 1.5))) chips
    c = 10**4.5
    expect = C_MPS / 1.023e6 * math.sqrt(0.25 / (2 * c) * (1 + 2 / (0.02 * c * 1.5)))
    assert signal.code_sigma_m(45.0, 1.023e6, 0.5, 0.5) == pytest.approx(expect)
    assert signal.code_sigma_m(45.0, 0.511e6, 0.5, 0.5) == pytest.approx(expect * 1.023 / 0.511)
    # J/S such that J/N0 = Q Rc: the noise density doubles, 3 dB loss
    js = 10 * math.log10(1.023e6) - 45.0
    assert signal.jamming_loss_db(js, 1.023e6) == pytest.approx(10 * math.log10(2.0))


def test_pseudorange_geometry_light_time_and_sagnac():
    cfg = Gnss(**QUIET)
    truth = _static_truth()
    m = simulate(cfg, default_almanacs(), truth, T0, rng_streams(3))
    k = 2
    cols = np.flatnonzero(m.tracked[k])
    assert len(cols) >= 12
    rx = m.rx_pos_m[k]
    isb = np.where(m.system[cols] == 2, cfg.glonass_isb_m, 0.0)
    # pseudorange = |sat(receive-time frame) - rx| + clock + isb - sat clock (no other error)
    geo = np.linalg.norm(m.sat_pos_m[k, cols] - rx, axis=1)
    np.testing.assert_allclose(m.pr_corrected_m[k, cols], geo + m.clock_bias_m[k] + isb, rtol=0, atol=1e-3)
    # independent check of light time + Sagnac: satellite at emission time in its own ECEF frame, plus the
    # first-order Sagnac term w/c (x_s y_r - y_s x_r)
    from oins.sensors.gnss.orbits import satellite_state

    alms = default_almanacs()
    recs = {(1, r.id): r for r in alms["GPS"].records} | {(2, r.id): r for r in alms["GLONASS"].records}
    for j in cols[:6]:
        name = "GPS" if m.system[j] == 1 else "GLONASS"
        tau = 0.07
        for _ in range(4):
            p, _, _, _ = satellite_state(name, recs[(m.system[j], m.prn[j])], np.array([m.t_gps_s[k] - tau]))
            p = p[0]
            rho = np.linalg.norm(p - rx) + 7.2921151467e-5 / C_MPS * (p[0] * rx[1] - p[1] * rx[0])
            tau = rho / C_MPS
        assert np.linalg.norm(m.sat_pos_m[k, j] - rx) == pytest.approx(rho, abs=0.02)


def test_pseudorange_rate_is_the_derivative(demo_truth_coarse):
    cfg = Gnss(**QUIET)
    tr = demo_truth_coarse
    rt = ReceiverTruth.from_trajectory(tr, np.arange(0.0, 60.0, 1.0))
    m = simulate(cfg, default_almanacs(), rt, T0, rng_streams(3))
    # without the receiver clock (its white-frequency noise moves the bias by ~0.1 m a second, which the
    # drift state does not carry) and with the model troposphere removed
    pr = m.pr_corrected_m - m.clock_bias_m[:, None]
    rate = m.rate_mps - m.clock_drift_mps[:, None]
    d = (pr[2:] - pr[:-2]) / 2.0
    mid = 0.5 * (rate[2:] + rate[:-2])
    ok = np.isfinite(d) & np.isfinite(mid)
    assert ok.sum() > 500
    np.testing.assert_allclose(d[ok], mid[ok], rtol=0, atol=0.02)


def test_receiver_clock_two_state_statistics():
    osc = clock.OSCILLATORS["TCXO"]
    phi, q = clock.clock_transition(1.0, osc)
    sb, sd = clock.clock_psd(osc)
    assert q[0, 0] == pytest.approx(sb + sd / 3) and q[1, 1] == pytest.approx(sd)
    rng = np.random.default_rng(5)
    n, runs = 50, 4000
    ends = np.array([[b[-1], d[-1]] for b, d in (clock.simulate_clock(n, 1.0, osc, rng, 0.0, 0.0) for _ in range(runs))])
    P = np.zeros((2, 2))
    for _ in range(n - 1):
        P = phi @ P @ phi.T + q
    np.testing.assert_allclose(np.cov(ends.T), P, rtol=0.1)
    assert clock.OSCILLATORS["OCXO"].h_m2 < osc.h_m2


def test_airframe_mask_hides_satellites_behind_the_raised_wing():
    alms = default_almanacs()
    level = simulate(Gnss(airframe_mask=True), alms, _static_truth(heading=0.0), T0, rng_streams(1))
    assert not (level.flags & FLAG_AIRFRAME_MASKED).any()
    # heading north, roll +15 deg (right wing down): the antenna's horizon dips to the east, rises to the west
    bank = simulate(Gnss(airframe_mask=True), alms, _static_truth(roll=math.radians(15.0)), T0, rng_streams(1))
    masked = (bank.flags & FLAG_AIRFRAME_MASKED) != 0
    assert masked.any()
    assert np.all(np.degrees(bank.el_rad[masked]) < 15.0)
    assert np.all(np.sin(bank.az_rad[masked]) < 0)  # all masked satellites are to the west (left, raised wing)
    assert not (bank.tracked & masked).any()
    assert np.array_equal(bank.visible, level.visible)


def test_deterministic_for_a_seed(demo_truth_coarse):
    from oins.scenarios.schema import load_scenario

    sc = load_scenario("demo")
    a, ta = simulate_scenario(sc, demo_truth_coarse, rng_streams(11), epoch_step_s=5.0)
    b, tb = simulate_scenario(sc, demo_truth_coarse, rng_streams(11), epoch_step_s=5.0)
    c, _ = simulate_scenario(sc, demo_truth_coarse, rng_streams(12), epoch_step_s=5.0)
    assert np.array_equal(a.pr_m, b.pr_m, equal_nan=True) and np.array_equal(ta.pos_m, tb.pos_m)
    assert not np.array_equal(a.pr_m, c.pr_m, equal_nan=True)
    assert (a.flags & FLAG_TRACKED).any()


def test_ins_minus_gnss_projects_the_ins_error(demo_truth_coarse):
    from oins.sensors.gnss.receiver import ins_minus_gnss

    cfg = Gnss(**QUIET)
    tr = demo_truth_coarse
    rt = ReceiverTruth.from_trajectory(tr, np.arange(0.0, 30.0, 1.0))
    m = simulate(cfg, default_almanacs(), rt, T0, rng_streams(3))
    # an "INS" 100 m east of the truth and 2 m/s too fast northwards
    m_e, n_e = earth.radii_of_curvature(tr.lat_rad, tr.ellipsoid)
    lon = tr.lon_rad + 100.0 / ((n_e + tr.h_m) * np.cos(tr.lat_rad))
    v = tr.v_n_mps + np.array([0.0, 2.0, 0.0])
    dpr, drate = ins_minus_gnss(m, tr.t_s, tr.lat_rad, lon, tr.h_m, v, tr.ellipsoid)
    u_e = np.cos(m.el_rad) * np.sin(m.az_rad)
    u_n = np.cos(m.el_rad) * np.cos(m.az_rad)
    ok = m.tracked
    np.testing.assert_allclose(dpr[ok], -100.0 * u_e[ok], atol=0.05)
    np.testing.assert_allclose(drate[ok], -2.0 * u_n[ok], atol=0.02)
