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
    """White errors drawn from the stated covariance (iono/tropo common parts included): the
    linearised global statistic is chi-square(m - n) and RAIM's decision (global test at pfa/2 or
    the largest w over its Bonferroni bound) fires with a rate in [pfa/2, pfa].

    The draws are independent: each count is Binomial(n_draws, p); the bounds are its
    1e-5 / 1 - 1e-5 quantiles at the rates that bracket p, so the test fails with probability
    < 1e-4 (all checks together) when the RAIM is right."""
    from scipy.stats import binom, norm

    from oins.sensors.gnss.error_budget import pseudorange_covariance

    sats, el = _sky(14, seed=5)
    sys = np.array([1] * 8 + [2] * 6)
    iono_m = 10.0 / np.sin(el) ** 0.5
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
    n = 200000
    e = rng.standard_normal((n, 14)) @ L.T
    T = np.einsum("ki,ij,kj->k", e, M, e)
    # standardised residuals: W r = M e, cov(M e) = M R M = M
    w = np.abs(e @ M) / np.sqrt(np.diag(M))
    q = 1e-5
    for pfa in (1e-2, 1e-3):
        k = int(np.sum(T > chi2.ppf(1 - pfa, 14 - 5)))
        assert binom.ppf(q, n, pfa) <= k <= binom.isf(q, n, pfa), (pfa, k)
        alarm = (T > chi2.ppf(1 - pfa / 2, 14 - 5)) | (w.max(axis=1) > norm.isf(pfa / (4 * 14)))
        k = int(alarm.sum())
        assert binom.ppf(q, n, pfa / 2) <= k <= binom.isf(q, n, pfa), (pfa, k)
    # the full solver agrees with the linearised statistics
    pr = np.linalg.norm(sats - RX, axis=1) + e[0]
    f = spp.solve_epoch(sats, pr, R, sys)
    assert f.test_statistic == pytest.approx(T[0], rel=1e-6)
    np.testing.assert_allclose(spp.w_test(H, f.residuals_m, R, P), w[0], rtol=1e-5)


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


# --- RAIM on simulated receiver measurements, over seeds -----------------------------------

#: false-alarm budget of the tests below, per epoch (the scenarios' default raim_pfa)
PFA = 1e-3
N_SEEDS, N_EPOCHS, EPOCH_STEP_S = 40, 50, 72.0


@pytest.fixture(scope="module")
def receiver_runs():
    """``N_SEEDS`` receiver runs (nominal simulated errors, the receiver's error budget matched
    to them), each ``N_EPOCHS`` epochs ``EPOCH_STEP_S`` apart, static at 4000 m; run ``s`` starts
    ``s`` x 90 min after 2018-09-13 00:00 UTC, so that the seeds span day and night ionospheres
    and the sky turns. Returns [(measurements, SPP track)]."""
    import datetime as dt

    from oins.sensors.gnss import timescale
    from oins.sensors.gnss.almanac import default_almanacs
    from oins.sensors.gnss.config import Gnss
    from oins.sensors.gnss.error_budget import simulation_matched_keys
    from oins.sensors.gnss.receiver import ReceiverTruth, simulate
    from oins.sensors.gnss.stage import rng_streams

    cfg = Gnss()
    cfg = cfg.model_copy(update=simulation_matched_keys(cfg))
    t = np.arange(N_EPOCHS) * EPOCH_STEP_S
    lat, lon = math.radians(45.0), math.radians(45.0)
    truth = ReceiverTruth(t, np.full(len(t), lat), np.full(len(t), lon), np.full(len(t), 4000.0),
                          np.zeros((len(t), 3)), np.broadcast_to(np.eye(3), (len(t), 3, 3)).copy(), earth.WGS84)
    t0 = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, tzinfo=dt.timezone.utc))
    alm = default_almanacs()
    out = []
    for s in range(1, N_SEEDS + 1):
        meas = simulate(cfg, alm, truth, t0 + 5400.0 * s, rng_streams(s))
        out.append((meas, spp.spp_track(meas, PFA, True, earth.WGS84)))
    return out


def test_raim_false_alarms_over_seeds(receiver_runs):
    """False alarms of RAIM on nominal simulated measurements, its covariance right.

    Per epoch the alarm probability is <= PFA; the epochs of one run are correlated (the
    signal-in-space error is constant over a run, the iono / tropo model errors drift over
    30-60 min), the runs are independent. By the union bound a run of n epochs alarms at all
    with probability <= n PFA, so the number of runs with an alarm is at most
    Binomial(N_SEEDS, n PFA) in distribution, whatever the correlation; the bound is its
    1 - 1e-3 quantile: the test fails with probability < 1e-3 when RAIM is right.
    """
    from scipy.stats import binom

    n_epochs = sum(int(tk.valid.sum()) for _, tk in receiver_runs)
    per_run = [int(tk.fault_detected.sum()) for _, tk in receiver_runs]
    runs_alarmed = sum(k > 0 for k in per_run)
    bound = binom.isf(1e-3, N_SEEDS, N_EPOCHS * PFA)
    print(f"RAIM false alarms: {sum(per_run)} in {n_epochs} epochs ({N_SEEDS} seeds), {runs_alarmed} runs alarmed "
          f"(bound {bound:.0f})")
    assert n_epochs == N_SEEDS * N_EPOCHS  # every epoch fixed (>= 14 satellites)
    assert runs_alarmed <= bound


def test_raim_detects_and_identifies_a_standardised_step(receiver_runs):
    """A step on one satellite, sized so that its w statistic has mean ``z_thr + 5`` (z_thr the
    w-test's Bonferroni bound): missed with probability <= Phi(-5) = 2.9e-7 each.

    Every tracked satellite in turn, at 3 epochs of 10 runs. The union bound over the trials
    gives the probability that any is missed (< 1e-3, asserted below). Identification (the
    faulty one excluded) is asserted on the trials where the union bound on a larger |w_j|,
    sum_j Phi(-d sqrt((1 - rho_ij) / 2)) + Phi(-d sqrt((1 + rho_ij) / 2)) (rho_ij the
    correlation of w_i and w_j), is below 1e-7; they must be most of the trials.
    """
    from scipy.stats import norm

    margin = 5.0
    miss_bound = ident_bound = 0.0
    trials = detected = ident_trials = ident_right = 0
    for meas, tk in receiver_runs[:10]:
        prc = meas.pr_corrected_m
        for k in (0, N_EPOCHS // 2, N_EPOCHS - 1):
            cols = np.flatnonzero(meas.tracked[k])
            m = len(cols)
            sats, sysk = meas.sat_pos_m[k, cols], meas.system[cols]
            R = meas.covariance(k, cols)
            W = np.linalg.inv(R)
            x = tk.pos_m[k]
            rho = np.linalg.norm(sats - x, axis=1)
            H = np.hstack([-(sats - x) / rho[:, None], (sysk[:, None] == np.unique(sysk)).astype(float)])
            P = np.linalg.inv(H.T @ W @ H)
            Q = W @ (R - H @ P @ H.T) @ W  # covariance of W r
            sens = np.sqrt(np.diag(Q))
            corr = Q / np.outer(sens, sens)
            d = norm.isf(PFA / (4 * m)) + margin
            for i in range(m):
                pr = prc[k, cols].copy()
                pr[i] += d / sens[i]
                f = spp.solve_epoch(sats, pr, R, sysk, x, True, PFA)
                trials += 1
                detected += f.fault_detected
                miss_bound += norm.cdf(-margin)
                r = np.delete(corr[i], i)
                b = float(np.sum(norm.cdf(-d * np.sqrt((1 - r) / 2)) + norm.cdf(-d * np.sqrt((1 + r) / 2))))
                if b < 1e-7:
                    ident_trials += 1
                    ident_bound += b
                    ident_right += f.excluded[:1] == [i]
    print(f"standardised step: {detected}/{trials} detected; faulty one excluded in {ident_right}/{ident_trials}")
    assert miss_bound + ident_bound < 1e-3
    assert detected == trials
    assert ident_trials >= 0.5 * trials and ident_right == ident_trials


def test_spp_weights_are_the_receivers_not_the_simulations():
    """The receiver's reported sigmas and the SPP covariance depend on the spp_* keys (its own
    datasheet budget), not on the simulated error parameters."""
    import datetime as dt

    from oins.sensors.gnss import timescale
    from oins.sensors.gnss.almanac import default_almanacs
    from oins.sensors.gnss.config import Gnss
    from oins.sensors.gnss.receiver import ReceiverTruth, simulate
    from oins.sensors.gnss.stage import rng_streams

    n = 5
    truth = ReceiverTruth(np.arange(n) * 1.0, np.full(n, 0.78), np.full(n, 0.79), np.full(n, 4000.0), np.zeros((n, 3)),
                          np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), earth.WGS84)
    t0 = timescale.utc_to_gps_seconds(dt.datetime(2018, 9, 13, 8, tzinfo=dt.timezone.utc))
    alm = default_almanacs()
    a = simulate(Gnss(), alm, truth, t0, rng_streams(1))
    b = simulate(Gnss(iono_residual=0.6, tropo_residual=0.3, multipath_zenith_m=1.0, multipath_low_m=4.0,
                      sis_sigma_m=3.0), alm, truth, t0, rng_streams(1))
    c = simulate(Gnss(spp_iono_residual_fraction=0.25, spp_sis_sigma_gps_m=0.5), alm, truth, t0, rng_streams(1))
    cols = np.flatnonzero(a.tracked[2])
    assert np.abs(a.pr_m[2, cols] - b.pr_m[2, cols]).max() > 1.0  # the errors differ ...
    np.testing.assert_array_equal(a.sigma_pr_m, b.sigma_pr_m)  # ... the receiver's assumptions do not
    np.testing.assert_array_equal(a.covariance(2, cols), b.covariance(2, cols))
    assert a.budget == b.budget
    np.testing.assert_array_equal(a.pr_m, c.pr_m, strict=False)
    assert not np.allclose(a.sigma_pr_m[2, cols], c.sigma_pr_m[2, cols])
    # another budget on the same receiver outputs is the receiver's report with that budget
    np.testing.assert_allclose(a.covariance(2, cols, c.budget), c.covariance(2, cols), rtol=1e-12)
