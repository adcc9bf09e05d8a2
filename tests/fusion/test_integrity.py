"""GNSS integrity monitor (oins.fusion.gnss_integrity) and its scoring: the wave-error state block
(Jacobians, propagation, start / stop), the common-mode spoofing test's distribution, the
jamming J/S inversion, the protection-level factors, the scoring of events against faults, and
end-to-end runs on the demo route (camera off: the tests are about GNSS / INS consistency):
coherent spoofing and a wave-structure ramp detected on every seed, no alarm on nominal data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from oins.testing import fly_filter_stages
from oins import earth
from oins.fusion import error_model as em
from oins.fusion.filter import ErrorStateFilter, _wave_step
from oins.fusion.filter_config import FilterConfig
from oins.fusion.gnss_integrity import common_mode_test, jamming_js_from_loss_db, protection_factors
from oins.fusion.integrity_events import IntegrityEvent, IntegrityLog
from oins.fusion.integrity_scoring import protection_bounding, score
from oins.fusion.measurements import N_X, Nominal, PseudorangeModel, RangeRateModel, numerical_jacobian
from oins.fusion.strapdown import NavState
from oins.rotations import C_nb_from_euler, quat_from_dcm
from oins.sensors import imu as imu_model


def _nominal(n_sat=6, n_wave=2):
    C = C_nb_from_euler(0.1, 0.05, 0.7)
    nav = NavState(math.radians(45.2), math.radians(45.3), 4000.0, np.array([20.0, 25.0, 3.0]), quat_from_dcm(C))
    return Nominal(nav, earth.WGS84, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=np.linspace(-2.0, 3.0, n_sat),
                   wave_m=np.array([[4.0, 0.05, 1e-4], [-2.0, -0.02, 0.0]])[:n_wave],
                   wave_sat=np.array([3, -1])[:n_wave])


def _sky(nominal, n, seed=1):
    r, _, _ = nominal.ecef()
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3)) + 1.5 * r / np.linalg.norm(r)
    d /= np.linalg.norm(d, axis=1)[:, None]
    return r + 2.2e7 * d, rng.normal(size=(n, 3)) * 3000.0, rng


def test_wave_states_enter_the_rows_with_the_right_jacobian():
    nom = _nominal()
    sat, vel, rng = _sky(nom, 5)
    cols = np.array([0, 2, 3, 4, 5])
    pr = PseudorangeModel(sat, rng.normal(size=5) + 2.2e7, np.zeros(5, bool), np.eye(5), sat_cols=cols)
    rr = RangeRateModel(sat, vel, rng.normal(size=5), np.eye(5), sat_cols=cols)
    e, r, a = nom.wave_cols(0)
    for m, col in ((pr, e), (rr, r)):
        y, H, _ = m(nom)
        np.testing.assert_allclose(H, numerical_jacobian(m, nom), rtol=1e-6, atol=1e-8)
        assert H[2, col] == 1.0 and np.count_nonzero(H[:, nom.block("wave")]) == 1  # row of column 3 only
    # the wave satellite's Gauss-Markov state is stopped: no H there, its estimate is the wave error's
    assert pr(nom)[1][2, N_X + 3] == 0.0 and pr(nom)[1][0, N_X + 0] == 1.0
    gm = nom.sat_bias_m.copy()
    gm[3] = 0.0
    nom0 = Nominal(nom.nav, nom.ellipsoid, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=gm)
    assert pr.predict(nom)[2] - pr.predict(nom0)[2] == pytest.approx(4.0)
    assert rr.predict(nom)[2] - rr.predict(nom0)[2] == pytest.approx(0.05)


def _filter(nom):
    n = nom.n_states
    P0 = np.diag(np.full(n, 1.0))
    P0[nom.block("wave"), nom.block("wave")] = 0.0
    P0[nom.block("sat"), nom.block("sat")] = 0.0
    grade = imu_model.GRADES["tactical"]
    f = ErrorStateFilter(nom, P0, em.noise_psd(grade), (1e-2, 1e-3), 1e-6, 1e-2)
    f.active[nom.block("sat")] = False
    return f


def test_start_propagate_and_stop_a_wave_slot():
    nom = _nominal()
    nom.wave_sat[:] = -1
    nom.wave_m[:] = 0.0
    f = _filter(nom)
    f.reset_satellite(3, 1.5)
    f.P[N_X + 3, em.IE] = f.P[em.IE, N_X + 3] = 0.3  # a cross-covariance to be carried over
    f.nominal.sat_bias_m[3] = 2.5
    f.start_wave(0, 3, (2.0, 0.1, 1e-3))
    e, r, a = nom.wave_cols(0)
    assert not f.active[N_X + 3] and f.active[[e, r, a]].all()
    assert f.nominal.wave_m[0, 0] == 2.5 and f.nominal.sat_bias_m[3] == 0.0
    assert f.P[e, e] == pytest.approx(1.5**2 + 2.0**2) and f.P[e, em.IE] == pytest.approx(0.3)
    assert f.P[r, r] == pytest.approx(0.01) and f.P[a, a] == pytest.approx(1e-6)
    # propagation of the slot alone: Phi = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]], white jerk of PSD q
    q, T = 1e-8, 2.0
    f.wave_accel_psd = q
    Pw = f.P[np.ix_([e, r, a], [e, r, a])].copy()
    f.propagate(f.nominal.nav, np.array([0.0, 0.0, 9.8]), np.zeros(3), T)
    Phi = np.array([[1.0, T, T**2 / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    Qd = q * np.array([[T**5 / 20, T**4 / 8, T**3 / 6], [T**4 / 8, T**3 / 3, T**2 / 2], [T**3 / 6, T**2 / 2, T]])
    Pn = f.P[np.ix_([e, r, a], [e, r, a])]
    # (the error state's row also carries its cross-covariance with the core, which propagates;
    # the rate and acceleration rows are exact)
    np.testing.assert_allclose(Pn[1:, 1:], (Phi @ Pw @ Phi.T + Qd)[1:, 1:], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(_wave_step(np.array([[1.0, 0.5, 0.1]]), T), [[1.0 + 1.0 + 0.2, 0.7, 0.1]])
    assert f.stop_wave(0) == 3
    assert not f.active[[e, r, a]].any() and f.nominal.wave_sat[0] == -1 and np.all(f.P[e] == 0.0)


def test_common_mode_statistic_is_chi_square_and_keeps_a_coherent_bias():
    rng = np.random.default_rng(5)
    m, q = 24, 9
    G = rng.normal(size=(m, q))
    A = rng.normal(size=(m, m)) * 0.2
    S = A @ A.T + np.diag(rng.uniform(0.5, 2.0, m))
    L = np.linalg.cholesky(S)
    T = []
    for _ in range(2000):
        y = L @ rng.standard_normal(m)
        th, C, keep, gain = common_mode_test(y, S, G, 1e9, q + 2)
        np.testing.assert_allclose(gain @ y, th, rtol=1e-9, atol=1e-12)
        T.append(th[:6] @ np.linalg.solve(C[:6, :6], th[:6]))
    T = np.array(T)
    # the mean of 2000 chi2(6) draws: 6 +- 4.9 sigma of sqrt(12 / 2000)
    assert abs(T.mean() - 6.0) < 4.9 * math.sqrt(12.0 / 2000)
    # a common-mode shift survives the snooping, a single bad row does not
    theta = np.zeros(q)
    theta[3] = 50.0 * math.sqrt(np.linalg.inv(G.T @ np.linalg.solve(S, G))[3, 3])
    y = L @ rng.standard_normal(m) + G @ theta
    y[7] += 40.0 * math.sqrt(S[7, 7])
    th, C, keep, _ = common_mode_test(y, S, G, 3.29, q + 2)
    assert not keep[7] and keep.sum() >= m - 2
    assert th[:6] @ np.linalg.solve(C[:6, :6], th[:6]) > stats.chi2.isf(1e-6, 6)


def test_jamming_js_inverts_the_receivers_loss():
    from oins.sensors.gnss import signal

    js = np.array([5.0, 15.0, 30.0, 50.0])
    for chip in (signal.CHIP_RATE_GPS_HZ, signal.CHIP_RATE_GLO_HZ):
        np.testing.assert_allclose(jamming_js_from_loss_db(signal.jamming_loss_db(js, chip), chip), js, atol=1e-9)
    assert jamming_js_from_loss_db(0.0, signal.CHIP_RATE_GPS_HZ) == -np.inf


def test_protection_factors_meet_the_integrity_risk():
    K_H, K_V, K_md = protection_factors(1e-7, 1e-3)
    # Rayleigh tail of a circular 2-D Gaussian of the major axis' sigma, two-sided Gaussian, one-sided Gaussian
    assert math.exp(-K_H**2 / 2) == pytest.approx(1e-7)
    assert 2 * stats.norm.sf(K_V) == pytest.approx(1e-7)
    assert stats.norm.sf(K_md) == pytest.approx(1e-3)
    # the 2-D Gaussian with the major axis' sigma on both axes bounds an elongated one: Monte Carlo
    rng = np.random.default_rng(2)
    e = rng.standard_normal((200000, 2)) * [1.0, 0.3]
    k = math.sqrt(-2 * math.log(1e-3))
    assert np.mean(np.hypot(e[:, 0], e[:, 1]) > k) <= 1e-3 * 1.3
    pb = protection_bounding([1.0, 5.0, 2.0], [0.0, 1.0, 9.0], [[2.0, 3.0], [4.0, 3.0], [np.nan, np.nan]])
    assert pb["epochs"] == 2 and pb["hpl_exceeded_share"] == 0.5 and pb["vpl_exceeded_share"] == 0.0


def test_scoring_matches_events_to_faults():
    from oins.sensors.gnss.config import GnssJammingFault, GnssSpoofingFault, GnssWaveFault

    faults = [GnssWaveFault(kind="gnss_wave", prn=16, start_s=100.0, end_s=200.0, c1_mps=0.05),
              GnssSpoofingFault(kind="gnss_spoofing", start_s=300.0),
              GnssJammingFault(kind="gnss_jamming", start_s=50.0, end_s=80.0, js_start_db=60.0, js_end_db=60.0)]
    log = IntegrityLog()
    log.add(10.0, "wave_error", "gnss", 30.0, 24.0, "add_states", "G05")  # false alarm: before any fault
    log.add(112.0, "wave_error", "gnss", 30.0, 24.0, "add_states", "G16")
    log.add(130.0, "wave_error", "gnss", 30.0, 24.0, "add_states", "R02")  # wrong satellite: false alarm
    log.add(301.0, "spoofing", "gnss", 900.0, 40.0, "exclude_gnss")
    log.add(350.0, "recovered", "gnss", 1.0, 40.0, "readmit")
    log.add(120.0, "vision_fade", "camera", 3.0, 10.0, "report")  # another source: counted, not scored
    m = score(log.events, faults, 400.0)
    d = {x["kind"]: x for x in m["detections"]}
    assert d["gnss_wave"]["detection_delay_s"] == 12.0 and d["gnss_spoofing"]["detection_delay_s"] == 1.0
    assert d["gnss_jamming"]["detection_delay_s"] is None
    assert m["false_alarms"] == 2 and {e["satellite"] for e in m["false_alarm_events"]} == {"G05", "R02"}
    assert m["exclusions"] == {"count": 1, "excluded_s": {"gnss": 49.0}}
    assert m["events"]["vision_fade"] == 1


def test_integrity_csv_collects_the_aiding_sources_logs(tmp_path):
    from types import SimpleNamespace

    from oins.fusion.filter_stage import integrity_events

    own = IntegrityLog()
    own.add(5.0, "spoofing", "gnss", 99.0, 40.0, "exclude_gnss")
    cam = SimpleNamespace(integrity=IntegrityLog([IntegrityEvent(2.0, "vision_fade", "camera", "", 1.0, 5.0, "report")]))
    ev = integrity_events(SimpleNamespace(integrity=own), [cam, SimpleNamespace()])
    assert [e.event for e in ev] == ["vision_fade", "spoofing"]


# --- end to end on the demo route (camera off) ---------------------------------------------------

SEEDS = (7, 1, 2)


def _runs(sc, tmp_path_factory, tag: str, duration_s: float) -> list:
    """``sc`` flown for every seed of SEEDS (the truth shared)."""
    first, out = None, []
    for s in SEEDS:
        ctx = fly_filter_stages(sc, tmp_path_factory.mktemp(f"{tag}{s}"), s, duration_s, first)
        first = first or ctx
        out.append(ctx)
    return out


def _demo(demo_scenario, faults):
    return demo_scenario.model_copy(update={"filter": FilterConfig(), "terrain": None, "camera": None,
                                            "radar_altimeter": None, "vision": None, "faults": faults})


@pytest.fixture(scope="module")
def spoofed_runs(demo_scenario, tmp_path_factory):
    """The demo with a coherent spoofer from 100 s drifting at 1 m/s, to 200 s, seeds SEEDS."""
    from oins.sensors.gnss.config import GnssSpoofingFault

    f = GnssSpoofingFault(kind="gnss_spoofing", start_s=100.0, offset_rate_enu_mps=(0.6, 0.8, 0.0))
    return _runs(_demo(demo_scenario, [f]), tmp_path_factory, "spoof", 200.0)


def test_coherent_spoofing_is_detected_and_gnss_excluded(spoofed_runs):
    """Every seed: detected within 30 s of the drift start, no other alarm, GNSS excluded from the
    detection to the end (no pseudorange row used), and the coasting error inside the filter's
    own 3-sigma at the end (the spoofer did not drag the solution before its exclusion)."""
    from oins.io import read_csv

    for ctx in spoofed_runs:
        m = ctx.metrics["integrity"]
        (d,) = m["detections"]
        assert d["detection_delay_s"] is not None and 0.0 <= d["detection_delay_s"] <= 30.0, m
        assert m["false_alarms"] == 0, m["false_alarm_events"]
        assert m["exclusions"]["count"] == 1
        res = ctx.products["filter"]
        t = res.solution.t_s
        after = t > d["detected_s"]
        assert res.n_used[after, 0].sum() == 0 and res.n_used[after, 1].sum() == 0
        cols, nav = read_csv(ctx.out_dir / "nav.csv")
        k = -1
        e = np.array([nav[k, cols.index("err_e_m")], nav[k, cols.index("err_n_m")]])
        P = res.P_nees[k][:2, :2]
        assert e @ np.linalg.solve(P, e) < stats.chi2.isf(1e-3, 2)
        rows = (ctx.out_dir / "integrity.csv").read_text().splitlines()
        assert rows[0] == "t_s,event,source,satellite,statistic,threshold,action" and ",spoofing,gnss," in rows[1]


@pytest.fixture(scope="module")
def wave_runs(demo_scenario, tmp_path_factory):
    """The demo with a 0.05 m/s ramp on GPS 20 (tracked at 45-58 deg) from 100 s to 200 s, to 260 s."""
    from oins.sensors.gnss.config import GnssWaveFault

    f = GnssWaveFault(kind="gnss_wave", system="GPS", prn=20, start_s=100.0, end_s=200.0, c1_mps=0.05)
    return _runs(_demo(demo_scenario, [f]), tmp_path_factory, "wave", 260.0)


def test_wave_ramp_is_detected_estimated_and_released(wave_runs):
    """Every seed: the ramp's satellite gets its states within 30 s of the start; at the fault's
    last epoch the rate estimate's errors, normalized by the filter's sigma, are N(0, 1) if the
    filter is consistent: their sum of squares inside chi2(N) at 1e-3 each side; the states are
    removed (or restarted) after the end; the horizontal error stays below 5 m."""
    z = []
    for ctx in wave_runs:
        m = ctx.metrics["integrity"]
        (d,) = m["detections"]
        assert d["detection_delay_s"] is not None and d["detection_delay_s"] <= 30.0, m
        (w,) = m["wave_estimates"]
        z.append(w["rate_error_sigmas"])
        acts = [e.action for e in ctx.products["filter"].integrity.events if e.satellite == "G20" and e.t_s > 200.0]
        assert acts and acts[0] in ("remove_states", "reset_states"), acts
        assert ctx.metrics["filter"]["horizontal_error_m"]["max"] < 5.0
    z = np.array(z)
    assert stats.chi2.ppf(1e-3, len(z)) < np.sum(z**2) < stats.chi2.isf(1e-3, len(z)), z


def test_nominal_runs_raise_no_alarm_and_the_protection_levels_bound_the_error(spoofed_runs, wave_runs):
    """Before the faults start (100 s, 3 seeds x 2 runs = 600 epochs of nominal data) no alarm of
    any kind: at the configured false-alarm rates (spoofing 1e-6 per epoch; wave 1e-6 per
    satellite and epoch, about 20 satellites) the chance of one is about 1e-2 in all; and the
    horizontal / vertical errors stay inside the protection levels at every epoch."""
    from oins.fusion.scoring import errors_against_truth

    for ctx in spoofed_runs + wave_runs:
        res = ctx.products["filter"]
        assert not [e for e in res.integrity.events if e.t_s < 100.0]
        err = errors_against_truth(res.solution, ctx.truth, stride=100)
        k = res.solution.t_s < 100.0
        assert np.all(err["horizontal_m"][k] <= res.protection_m[k, 0])
        assert np.all(np.abs(err["up_m"][k]) <= res.protection_m[k, 1])


def test_signal_in_space_states_enter_the_pseudoranges_beside_the_wave_states():
    """The ``sis`` block: one state per satellite column, in every pseudorange row of its
    satellite (the wave satellite's too), none in the rates; H matches finite differences; it is
    a Gauss-Markov state of ``sis_gm`` (sigma, tau): after tau alone its variance from 0 is
    sigma^2 (1 - e^-2)."""
    base = _nominal()
    nom = Nominal(base.nav, base.ellipsoid, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=base.sat_bias_m,
                  sis_m=np.linspace(0.7, -0.4, 6), wave_m=base.wave_m, wave_sat=base.wave_sat)
    sat, vel, rng = _sky(nom, 5)
    cols = np.array([0, 2, 3, 4, 5])
    pr = PseudorangeModel(sat, rng.normal(size=5) + 2.2e7, np.zeros(5, bool), np.eye(5), sat_cols=cols)
    rr = RangeRateModel(sat, vel, rng.normal(size=5), np.eye(5), sat_cols=cols)
    sb = nom.block("sis")
    for m in (pr, rr):
        _, H, _ = m(nom)
        np.testing.assert_allclose(H, numerical_jacobian(m, nom), rtol=1e-6, atol=1e-8)
    H = pr(nom)[1]
    np.testing.assert_array_equal(H[:, sb], np.eye(6)[cols])  # the wave satellite (column 3) too
    assert not rr(nom)[1][:, sb].any()
    no_sis = Nominal(nom.nav, nom.ellipsoid, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=base.sat_bias_m,
                     wave_m=base.wave_m, wave_sat=base.wave_sat)
    np.testing.assert_allclose(pr.predict(nom) - pr.predict(no_sis), nom.sis_m[cols])
    f = ErrorStateFilter(nom, np.zeros((nom.n_states, nom.n_states)), em.noise_psd(imu_model.GRADES["tactical"]),
                         (1e-2, 1e-3), 1e-6, 1e-2)
    f.sis_gm = (0.6, 7200.0)
    f.active[:] = False
    f.active[:N_X] = True
    f.start_sis(2)
    i = sb.start + 2
    assert f.P[i, i] == pytest.approx(0.36) and f.nominal.sis_m[2] == 0.0
    f.P[i, i] = 0.0
    for _ in range(72):
        f.propagate(nom.nav, np.array([0.0, 0.0, 9.8]), np.zeros(3), 100.0)
    assert f.P[i, i] == pytest.approx(0.36 * (1 - math.exp(-2.0)), rel=1e-3)
    f.drop_sis(2)
    assert not f.active[i] and not f.P[i].any()


def test_spoofing_window_covariance_counts_the_shared_multipath():
    """The window's mean fit: its covariance (``_window_cov``) equals the scatter of the mean of
    ``A_k m_k`` over 20000 draws of multipath ``m_k`` that is a Gauss-Markov sequence per
    satellite (``multipath_tau_s``); with no satellite common to two epochs it is sum C_k / n^2."""
    from collections import deque

    from oins.fusion.filter_config import FilterConfig
    from oins.fusion.gnss_integrity import GnssIntegrityMonitor

    rng = np.random.default_rng(5)
    p, n, tau = 8, 10, 20.0
    mon = object.__new__(GnssIntegrityMonitor)
    mon.cfg = FilterConfig(multipath_tau_s=tau)
    mon.theta_hist = deque()
    cols, sig = np.arange(p), rng.uniform(0.3, 1.5, p)
    A0 = rng.normal(size=(6, p)) * 0.3
    A = [A0 + rng.normal(size=(6, p)) * 0.02 for _ in range(n)]  # the geometry changes little in 10 s
    for k in range(n):
        mon.theta_hist.append((np.zeros(6), A[k] @ np.diag(sig**2) @ A[k].T, float(k), A[k], cols, sig))
    C_pred = mon._window_cov()
    rho = math.exp(-1.0 / tau)
    draws = 20000
    m = rng.standard_normal((draws, p)) * sig
    total = np.zeros((draws, 6))
    for k in range(n):
        if k:
            m = rho * m + math.sqrt(1 - rho**2) * rng.standard_normal((draws, p)) * sig
        total += m @ A[k].T
    C_mc = np.cov((total / n).T)
    tol = 5 * np.sqrt((np.outer(np.diag(C_pred), np.diag(C_pred)) + C_pred**2) / draws)
    assert np.all(np.abs(C_mc - C_pred) < tol)
    independent = sum(h[1] for h in mon.theta_hist) / n**2
    assert np.trace(C_pred) > 5 * np.trace(independent)  # tau >> window: hardly any averaging (n = 10)
    mon.theta_hist = deque((h[0], h[1], h[2], h[3], h[4] + 100 * k, h[5]) for k, h in enumerate(mon.theta_hist))
    np.testing.assert_allclose(mon._window_cov(), independent, rtol=1e-12)
