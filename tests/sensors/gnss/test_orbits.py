"""Orbits: GPS radii and periods, the ICD GLONASS worked example, an independent re-implementation."""

import datetime as dt
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from oins import earth
from oins.sensors.gnss import almanac, orbits, timescale

OMEGA_E = 7.2921151467e-5


def _eci(pos_ecef, t):
    """Rotate ECEF positions (N,3) at times t (N,) s into an inertial frame aligned with ECEF at t=0."""
    th = OMEGA_E * (t - t[0])
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * pos_ecef[:, 0] - s * pos_ecef[:, 1], s * pos_ecef[:, 0] + c * pos_ecef[:, 1], pos_ecef[:, 2]], -1)


def _nodal_period(system, rec, t0):
    t = t0 + np.arange(0.0, 2 * 86400.0, 30.0)
    p, _, _, _ = orbits.satellite_state(system, rec, t, "WGS84")
    z = _eci(p, t)[:, 2]
    k = np.flatnonzero((z[:-1] < 0) & (z[1:] >= 0))
    tc = t[k] - z[k] * (t[k + 1] - t[k]) / (z[k + 1] - z[k])  # ascending node crossings, linear interpolation
    return np.diff(tc).mean(), p


@pytest.mark.parametrize("name, day", [
    ("yuma_gps_week2086_2020-01-01_maast.alm", dt.datetime(2020, 1, 1, 12)),
    ("gps_MCCJ_180913.agp", dt.datetime(2018, 9, 13, 8)),
])
def test_gps_radius_and_period(name, day):
    alm = almanac.load_almanac(almanac.data_path(name), day)
    t0 = timescale.utc_to_gps_seconds(day)
    for rec in alm.healthy():
        period, p = _nodal_period("GPS", rec, t0)
        r = np.linalg.norm(p, axis=1)
        assert abs(r.mean() / 1e3 - 26560.0) < 100.0, rec.prn
        assert abs(period - (11 * 3600 + 58 * 60)) < 60.0, (rec.prn, period)


def test_glonass_radius_and_period():
    alm = almanac.default_almanacs()["GLONASS"]
    t0 = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, 8))
    for rec in alm.healthy():
        period, p = _nodal_period("GLONASS", rec, t0)
        assert abs(np.linalg.norm(p, axis=1).mean() / 1e3 - 25510.0) < 100.0
        # draconic period = 43200 s + delta_T (11 h 15 min 44 s nominal)
        assert period == pytest.approx(43200.0 + rec.delta_t_s, abs=30.0)


def test_glonass_icd_worked_example():
    """ICD GLONASS edition 5.1, appendix A.3.2 example: N_A = 1452, position at N = 1453, t = 51300 s."""
    pos, vel = orbits.glonass_state_from_elements(
        lambda_rad=-0.293967247009277 * math.pi, delta_i_rad=0.00987052917480469 * math.pi,
        w_rad=0.57867431640625 * math.pi, ecc=0.000432968139648438, delta_t_s=-2655.98046875,
        delta_t_dot=6.103515625e-05, dt_pr_s=(1453 - 1452) * 86400.0 + 51300.0 - 33571.625)
    # the ICD's results, km and km/s; reproduced here to 1 mm and 1 mm/s
    np.testing.assert_allclose(pos[0], [10697.116424527978, 21058.292414091822, -9635.6794316575106], rtol=0, atol=1e-6)
    np.testing.assert_allclose(vel[0], [-0.68610081793104882, -1.1365486509759850, -3.2499858708515017], rtol=0, atol=1e-6)


def _gps_independent(rec, t):
    """Same elements, different formulation: scalar root-finding for Kepler, rotation matrices, ECI->ECEF."""
    mu = 3.986005e14
    a = rec.sqrt_a_m05**2
    n = math.sqrt(mu / a**3)
    tk = t - rec.t_oa_gps_s
    M = rec.m0_rad + n * tk
    E = brentq(lambda E: E - rec.ecc * math.sin(E) - M, M - 1.0, M + 1.0)
    # perifocal position
    r_pf = np.array([a * (math.cos(E) - rec.ecc), a * math.sqrt(1 - rec.ecc**2) * math.sin(E), 0.0])
    def R3(x):
        return np.array([[math.cos(x), -math.sin(x), 0], [math.sin(x), math.cos(x), 0], [0, 0, 1]])
    def R1(x):
        return np.array([[1, 0, 0], [0, math.cos(x), -math.sin(x)], [0, math.sin(x), math.cos(x)]])
    # inertial node longitude: Omega0 is referred to Greenwich at the start of the week
    week_start = rec.t_oa_gps_s - rec.toa_s
    node_inertial = rec.omega0_rad + rec.omega_dot_radps * tk
    r_i = R3(node_inertial) @ R1(rec.i0_rad) @ R3(rec.w_rad) @ r_pf
    return R3(-OMEGA_E * (t - week_start)) @ r_i


def test_gps_matches_independent_formula():
    alm = almanac.default_almanacs()["GPS"]
    t0 = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, 8))
    ts = t0 + np.array([0.0, 3600.0, 20000.0, 86400.0])
    for rec in alm.records[:8]:
        p, v, _, _ = orbits.gps_state(rec, ts)
        for k, t in enumerate(ts):
            np.testing.assert_allclose(p[k], _gps_independent(rec, t), rtol=0, atol=1e-3)
        # velocity = derivative of position (central difference over 2 s: truncation 6e-5 m/s,
        # rounding of the 1.2e9 s epochs 4e-4 m/s)
        pp, _, _, _ = orbits.gps_state(rec, ts + 1.0)
        pm, _, _, _ = orbits.gps_state(rec, ts - 1.0)
        np.testing.assert_allclose(v, (pp - pm) / 2.0, rtol=0, atol=2e-3)


def test_satellite_clock_from_af0_af1():
    rec = almanac.default_almanacs()["GPS"].records[0]
    t = rec.t_oa_gps_s + np.array([-3600.0, 0.0, 7200.0])
    _, _, clk, rate = orbits.gps_state(rec, t)
    np.testing.assert_allclose(clk, rec.af0_s + rec.af1_sps * np.array([-3600.0, 0.0, 7200.0]), rtol=0, atol=1e-18)
    np.testing.assert_allclose(rate, rec.af1_sps)
    g = almanac.default_almanacs()["GLONASS"].records[0]
    _, _, clk, _ = orbits.glonass_state(g, np.array([g.node_epoch_gps_s]))
    assert clk[0] == -g.tau_n_s


def test_datum_conversion_uses_helmert():
    t = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, 8)) + np.array([0.0, 100.0])
    g = almanac.default_almanacs()["GLONASS"].records[3]
    p_pz, v_pz, _, _ = orbits.satellite_state("GLONASS", g, t, "PZ90.11")
    p_w, v_w, _, _ = orbits.satellite_state("GLONASS", g, t, "WGS84")
    np.testing.assert_allclose(p_w, earth.pz90_to_wgs84(p_pz), rtol=0, atol=1e-6)
    assert 0.05 < np.linalg.norm(p_w - p_pz, axis=1).max() < 2.0  # PZ-90.11 vs WGS-84: decimetres at GNSS orbits
    s = almanac.default_almanacs()["GPS"].records[3]
    p1, _, _, _ = orbits.satellite_state("GPS", s, t, "PZ90.11")
    p2, _, _, _ = orbits.satellite_state("GPS", s, t, "WGS84")
    np.testing.assert_allclose(earth.wgs84_to_pz90(p2), p1, rtol=0, atol=1e-6)
