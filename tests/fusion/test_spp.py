"""SPP (weighted least squares, GPS + GLONASS) with DOP, and RAIM fault detection and exclusion."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from oins import earth
from oins.fusion import spp

RX = np.array(earth.geodetic_to_ecef(math.radians(45.0), math.radians(45.0), 4000.0))


def _sky(n, seed=0):
    """n satellites at 20200 km altitude at random azimuths, elevations 10..85 deg, ECEF."""
    rng = np.random.default_rng(seed)
    el = np.radians(rng.uniform(10, 85, n))
    az = np.radians(rng.uniform(0, 360, n))
    enu = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)
    C = earth.C_en(math.radians(45.0), math.radians(45.0))
    u = enu @ C.T
    # distance along u to a sphere of radius 26560 km
    b = u @ RX
    d = -b + np.sqrt(b * b - RX @ RX + 26560e3**2)
    return RX + u * d[:, None], el


def test_noiseless_fix_is_exact_with_two_clocks():
    sats, _ = _sky(12)
    sys = np.array([1] * 7 + [2] * 5)
    clocks = {1: 1234.5, 2: 1234.5 + 17.0}
    pr = np.linalg.norm(sats - RX, axis=1) + np.array([clocks[s] for s in sys])
    f = spp.solve_epoch(sats, pr, np.full(12, 3.0), sys)
    assert f.valid and not f.fault_detected
    np.testing.assert_allclose(f.pos_m, RX, atol=1e-5)
    assert f.clocks_m[1] == pytest.approx(1234.5, abs=1e-5) and f.clocks_m[2] == pytest.approx(1251.5, abs=1e-5)
    assert f.test_statistic < 1e-10


def test_dops_closed_form():
    """Zenith + 3 satellites on the horizon 120 deg apart: H^T H is diagonal -> HDOP = 2/sqrt(3) ... by hand."""
    C = earth.C_en(math.radians(45.0), math.radians(45.0))
    u_enu = np.array([[0, 0, 1.0]] + [[math.sin(a), math.cos(a), 0.0] for a in np.radians([0, 120, 240])])
    H = np.hstack([-(u_enu @ C.T), np.ones((4, 1))])
    g, p, h, v = spp.dops(H, RX)
    # ENU: sum of e^2 = sum of n^2 = 1.5, up: zenith 1 with the clock column -> Q_uu = (4/3) / (1 * 4/3 ...)
    Hn = np.hstack([-u_enu, np.ones((4, 1))])
    Q = np.linalg.inv(Hn.T @ Hn)
    assert h == pytest.approx(math.sqrt(2 / 1.5)) and h == pytest.approx(math.sqrt(Q[0, 0] + Q[1, 1]))
    assert v == pytest.approx(math.sqrt(Q[2, 2])) and p == pytest.approx(math.sqrt(h * h + v * v))
    assert g == pytest.approx(math.sqrt(np.trace(Q)))


def test_fix_converges_from_the_earth_centre_and_weights_matter():
    sats, el = _sky(10, seed=3)
    sys = np.ones(10, dtype=int)
    rng = np.random.default_rng(2)
    sig = 1.0 / np.sin(el)
    errs = []
    for _ in range(200):
        pr = np.linalg.norm(sats - RX, axis=1) + 50.0 + rng.standard_normal(10) * sig
        w = spp.solve_epoch(sats, pr, sig, sys, raim=False)
        u = spp.solve_epoch(sats, pr, np.ones(10), sys, raim=False)
        errs.append((np.linalg.norm(w.pos_m - RX), np.linalg.norm(u.pos_m - RX)))
    e = np.array(errs)
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < np.sqrt(np.mean(e[:, 1] ** 2))


def test_chi_square_false_alarm_rate_is_sized():
    """White errors drawn from the stated covariance (iono/tropo common parts included): alarm rate ~ pfa."""
    sats, el = _sky(14, seed=5)
    sys = np.array([1] * 8 + [2] * 6)
    iono_m = 10.0 / np.sin(el) ** 0.5
    from oins.sensors.gnss.receiver import pseudorange_covariance

    R = pseudorange_covariance(np.full(14, 1.5), iono_m, 2.0 / np.sin(el), 0.23, 0.09)
    L = np.linalg.cholesky(R)
    rng = np.random.default_rng(9)
    f0 = spp.solve_epoch(sats, np.linalg.norm(sats - RX, axis=1), R, sys, raim=False)
    # linearised statistic T = e^T (W - W H P H^T W) e for many draws
    rho = np.linalg.norm(sats - f0.pos_m, axis=1)
    H = np.hstack([-(sats - f0.pos_m) / rho[:, None], (sys[:, None] == np.array([1, 2])).astype(float)])
    W = np.linalg.inv(R)
    P = np.linalg.inv(H.T @ W @ H)
    M = W - W @ H @ P @ H.T @ W
    e = rng.standard_normal((200000, 14)) @ L.T
    T = np.einsum("ki,ij,kj->k", e, M, e)
    for pfa in (1e-2, 1e-3):
        rate = np.mean(T > chi2.ppf(1 - pfa, 14 - 5))
        assert rate == pytest.approx(pfa, rel=0.3)
    assert np.mean(T > chi2.ppf(1 - 1e-4, 9)) <= 1e-3
    # the full solver agrees with the linearised statistic
    pr = np.linalg.norm(sats - RX, axis=1) + e[0]
    assert spp.solve_epoch(sats, pr, R, sys).test_statistic == pytest.approx(T[0], rel=1e-6)


def test_raim_detects_and_excludes_a_step():
    sats, _ = _sky(12, seed=1)
    sys = np.ones(12, dtype=int)
    pr = np.linalg.norm(sats - RX, axis=1) + 10.0
    pr[4] += 100.0
    f = spp.solve_epoch(sats, pr, np.ones(12), sys, pfa=1e-4)
    assert f.fault_detected and f.excluded == [4] and not f.fault_remaining
    np.testing.assert_allclose(f.pos_m, RX, atol=1e-5)
    assert np.isnan(f.residuals_m[4]) and not f.used[4]
    with pytest.raises(Exception, match="pfa"):
        spp.solve_epoch(sats, pr, np.ones(12), sys, pfa=0.0)


def test_raim_monte_carlo_on_seed_male(gnss_seed_male_run):
    """Seed-male geometry and the simulator's nominal (correlated) errors; a 30 m step on one satellite.

    Per epoch (every 60 s, >= 6 satellites), satellites drawn with a fixed seed among all tracked
    ones (5 deg and up) get the step in turn. Required: detection >= 99 %, the faulty one excluded in >= 95 % of the detections,
    false alarms <= 1e-3 per epoch on the nominal epochs.
    """
    sc, _, meas, _ = gnss_seed_male_run
    pfa = sc.gnss.raim_pfa
    prc = meas.pr_corrected_m
    rng = np.random.default_rng(2024)
    n_nom = fa = det = right = trials = 0
    for k in range(len(meas.t_s)):
        cols = np.flatnonzero(meas.tracked[k])
        if len(cols) < 6:
            continue
        R = meas.covariance(k, cols)
        f = spp.solve_epoch(meas.sat_pos_m[k, cols], prc[k, cols], R, meas.system[cols], None, True, pfa)
        n_nom += 1
        fa += f.fault_detected
        if k % 6:
            continue
        for i in rng.choice(len(cols), size=min(4, len(cols)), replace=False):
            pr = prc[k, cols].copy()
            pr[i] += 30.0
            g = spp.solve_epoch(meas.sat_pos_m[k, cols], pr, R, meas.system[cols], f.pos_m, True, pfa)
            trials += 1
            det += g.fault_detected
            right += g.fault_detected and g.excluded[:1] == [int(i)]
    assert n_nom > 600 and trials > 400
    assert det / trials >= 0.99, f"detected {det}/{trials}"
    assert right / det >= 0.95
    assert fa / n_nom <= 1e-3
