"""Strapdown mechanization: round trip of ideal IMU data, Schuler oscillation, vertical modes."""

import math

import numpy as np
import pytest

from oins import earth
from oins.errors import InputError, ValidationError
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import Strapdown, mechanization_rhs, state_from_truth
from oins.rotations import quat_from_dcm
from oins.fusion.strapdown import NavState

ARCSEC = math.pi / (180 * 3600)


@pytest.fixture(scope="module")
def round_trip(seed_male_truth_x2, seed_male_ideal_imu):
    fine, imu = seed_male_truth_x2, seed_male_ideal_imu
    sd = Strapdown(fine.ellipsoid, "external")
    sol = sd.run(state_from_truth(fine), imu.t_s, imu.dtheta_rad, imu.dv_mps,
                 h_ext_m=fine.h_m[::2], v_u_ext_mps=fine.v_n_mps[::2, 2])
    return sol, errors_against_truth(sol, fine, stride=2)


def test_ideal_imu_round_trip_30_min(round_trip):
    # straight flight before the first turn: round-off only (1e-6 m, 5e-12 rad, 5e-10 m/s)
    sol, err = round_trip
    i30 = int(np.searchsorted(sol.t_s, 1800.0))
    assert abs(sol.t_s[i30] - 1800.0) < 1e-6
    assert np.max(err["horizontal_m"][: i30 + 1]) < 1e-4
    assert np.max(np.linalg.norm(err["attitude_rad"][: i30 + 1], axis=1)) < 1e-3 * ARCSEC
    assert np.max(np.abs(err["v_n_mps"][: i30 + 1])) < 1e-7


def test_ideal_imu_round_trip_whole_route(round_trip, seed_male_truth_x2):
    # each turn leaves ~3e-6 m/s (the strapdown's second-order velocity update, falling as
    # T^2), a Schuler oscillation of ~ dv / w_s = 2.4 mm: 5 mm over the route's two turns
    sol, err = round_trip
    assert sol.t_s[-1] == pytest.approx(seed_male_truth_x2.t_s[-1])
    assert sol.t_s[-1] > 1.8 * 3600
    assert np.max(err["horizontal_m"]) < 0.02


def test_ideal_imu_round_trip_through_first_turn(seed_male_truth_x2, seed_male_ideal_imu):
    """From 60 s before the first turn to 100 s after its roll-in (the turn takes ~40 s), started
    from the truth: within 1 mm. (Stepped 10 Hz roll-rate commands meeting the two-sample
    coning correction left 13.5 cm here.)"""
    fine, imu = seed_male_truth_x2, seed_male_ideal_imu
    switch = int(np.flatnonzero(np.diff(fine.leg))[0]) + 1  # the first turn starts at the leg switch
    k0 = (switch - 2 * 6000) // 2  # IMU edge 60 s before it
    k1 = k0 + 16000
    win = fine.slice(2 * k0, 2 * k1 + 1)
    assert np.degrees(np.abs(win.roll_rad)).max() > 14.9  # the window holds the turn
    assert np.degrees(np.abs(win.roll_rad[-1])) < 0.5  # and its roll-out
    prev = (imu.dtheta_rad[k0 - 1], imu.dv_mps[k0 - 1])
    before = fine.slice(2 * k0 - 2, 2 * k0 - 1)
    prev_state = (before.lat_rad[0], before.h_m[0], *before.v_n_mps[0])
    sol = Strapdown(fine.ellipsoid, "external").run(
        state_from_truth(win), imu.t_s[k0:k1 + 1], imu.dtheta_rad[k0:k1], imu.dv_mps[k0:k1],
        h_ext_m=win.h_m[::2], v_u_ext_mps=win.v_n_mps[::2, 2], prev_increments=prev, prev_state=prev_state)
    err = errors_against_truth(sol, win, stride=2)
    assert np.max(err["horizontal_m"]) < 1e-3
    assert np.max(np.linalg.norm(err["attitude_rad"], axis=1)) < 1e-3 * ARCSEC


def test_free_vertical_channel_first_30_min(seed_male_truth_x2, seed_male_ideal_imu):
    fine, imu = seed_male_truth_x2, seed_male_ideal_imu
    k = 180000
    sol = Strapdown(fine.ellipsoid, "free").run(state_from_truth(fine), imu.t_s[: k + 1], imu.dtheta_rad[:k],
                                                 imu.dv_mps[:k], record_every=1000)
    err = errors_against_truth(sol, fine, stride=2000)
    assert np.max(np.abs(err["up_m"])) < 1.0
    assert err["horizontal_m"][-1] < 1.0


def _stationary(lat, T, n, ell=earth.WGS84):
    g = float(earth.gravity_somigliana(lat, 0.0, ell))
    w_b = earth.omega_ie_n(lat, ell)  # body = ENU (level, heading north)
    t = np.arange(n + 1) * T
    return t, np.tile(w_b * T, (n, 1)), np.tile(np.array([0.0, 0.0, g]) * T, (n, 1))


def _schuler_period_min(vertical):
    lat = math.radians(45.0)
    T = 0.1
    n = int(3.2 * 5063 / T)
    t, dth, dv = _stationary(lat, T, n)
    s0 = NavState(lat, 0.0, 0.0, np.array([0.0, 0.1, 0.0]), quat_from_dcm(np.eye(3)))
    kw = dict(h_ext_m=np.zeros(n + 1), v_u_ext_mps=np.zeros(n + 1)) if vertical == "external" else {}
    sol = Strapdown(earth.WGS84, vertical).run(s0, t, dth, dv, record_every=10, **kw)
    e2 = np.sum(sol.v_n_mps[:, :2] ** 2, axis=1)  # |dv|^2 = v0^2 cos^2(w_s t): minima every T_s / 2
    i = np.flatnonzero((e2[1:-1] < e2[:-2]) & (e2[1:-1] <= e2[2:])) + 1
    # parabolic refinement of each minimum
    tm = []
    for j in i:
        y0, y1, y2 = e2[j - 1], e2[j], e2[j + 1]
        tm.append(sol.t_s[j] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (sol.t_s[1] - sol.t_s[0]))
    tm = np.asarray(tm)
    assert len(tm) >= 5
    return 2.0 * np.mean(np.diff(tm)) / 60.0, sol


def test_schuler_period_stationary_45_deg():
    period, sol = _schuler_period_min("external")
    assert period == pytest.approx(84.4, abs=0.5)
    # the amplitude stays bounded (Schuler-tuned), the position error stays ~ v0 / w_s
    ws = 2 * math.pi / (period * 60)
    assert np.max(np.abs(sol.v_n_mps[:, :2])) < 0.1 * 1.01
    north = (sol.lat_rad - sol.lat_rad[0]) * earth.radii_of_curvature(sol.lat_rad[0])[0]
    assert np.max(np.abs(north)) < 0.1 / ws * 1.05


def test_mechanization_rhs_stationary_is_at_rest():
    lat = math.radians(45.0)
    g = float(earth.gravity_somigliana(lat, 0.0))
    C = np.eye(3)
    d = mechanization_rhs(lat, 0.3, 0.0, np.zeros(3), C, np.array([0.0, 0.0, g]), earth.omega_ie_n(lat), earth.WGS84)
    assert d[0] == 0 and d[1] == 0 and d[2] == 0
    np.testing.assert_allclose(d[3], 0.0, atol=1e-12)
    np.testing.assert_allclose(d[4], 0.0, atol=1e-18)


def test_baro_mode_bounds_the_vertical_channel():
    lat = math.radians(45.0)
    T = 0.1
    n = 20000
    t, dth, dv = _stationary(lat, T, n)
    dv[:, 2] += 1e-3 * T  # 0.1 mg vertical accelerometer bias: free channel diverges
    s0 = NavState(lat, 0.0, 0.0, np.zeros(3), quat_from_dcm(np.eye(3)))
    free = Strapdown(earth.WGS84, "free").run(s0, t, dth, dv)
    baro = Strapdown(earth.WGS84, "baro").run(s0, t, dth, dv, h_ext_m=np.zeros(n + 1))
    assert abs(free.h_m[-1]) > 1000.0
    # steady state of the damped loop: dh = b / k2 = 1e-3 / 1e-4 = 10 m
    assert baro.h_m[-1] == pytest.approx(1e-3 / 1e-4, rel=0.05)


def test_bad_inputs():
    t, dth, dv = _stationary(0.7, 0.01, 10)
    s0 = NavState(0.7, 0.0, 0.0, np.zeros(3), quat_from_dcm(np.eye(3)))
    with pytest.raises(ValidationError):
        Strapdown(earth.WGS84, "sideways")
    with pytest.raises(ValidationError):
        Strapdown(earth.WGS84, "external").run(s0, t, dth, dv)
    bad = dth.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InputError, match="sample 4"):
        Strapdown(earth.WGS84).run(s0, t, bad, dv)
    with pytest.raises(InputError, match=r"h_ext_m"):
        Strapdown(earth.WGS84, "baro").run(s0, t, dth, dv, h_ext_m=np.zeros(5))


# --- the two integration paths (interval by interval, by windows) ------------------------------

@pytest.fixture(scope="module")
def demo_tactical(demo_scenario):
    """200 s of the demo (straight flight, then its 90 deg turn), tactical-grade increments."""
    from oins.scenarios.trajectory import generate
    from oins.sensors.imu import draw_errors, simulate

    fine = generate(demo_scenario.route.spec(), duration_s=200.0, oversample=2)
    rng = np.random.default_rng(5)
    return fine, simulate(fine, draw_errors("tactical", rng), rng, oversample=2)


def _position_difference_m(a, b):
    m_m, n_m = earth.radii_of_curvature(a.lat_rad, earth.WGS84)
    return np.max(np.hypot((a.lat_rad - b.lat_rad) * (m_m + a.h_m),
                           (a.lon_rad - b.lon_rad) * (n_m + a.h_m) * np.cos(a.lat_rad)) + np.abs(a.h_m - b.h_m))


@pytest.mark.parametrize("vertical", ["free", "baro", "external"])
def test_windows_match_the_interval_loop(demo_tactical, vertical):
    """The window solver against the interval-by-interval loop (the implementation before the
    windows, bit for bit): round-off only, 1e-9 m here."""
    fine, imu = demo_tactical
    h_ext = fine.h_m[::2] + 3.0 * np.sin(imu.t_s / 50.0)  # a baro height that differs
    kw = {"free": {}, "baro": dict(h_ext_m=h_ext), "external": dict(h_ext_m=fine.h_m[::2], v_u_ext_mps=fine.v_n_mps[::2, 2])}[vertical]
    i0 = 3000  # start mid-flight, continuing from the edge before (segment API)
    s0 = state_from_truth(fine, 2 * i0)
    prev = dict(prev_increments=(imu.dtheta_rad[i0 - 1], imu.dv_mps[i0 - 1]),
                prev_state=(fine.lat_rad[2 * i0 - 2], fine.h_m[2 * i0 - 2], *fine.v_n_mps[2 * i0 - 2]))
    args = (s0, imu.t_s[i0:], imu.dtheta_rad[i0:], imu.dv_mps[i0:])
    kw = {k: v[i0:] for k, v in kw.items()}
    sd = Strapdown(fine.ellipsoid, vertical)
    for every in (1, 7):
        windows = sd.run(*args, record_every=every, method="windows", **kw, **prev)
        loop = sd.run(*args, record_every=every, method="loop", **kw, **prev)
        np.testing.assert_array_equal(windows.t_s, loop.t_s)
        assert _position_difference_m(windows, loop) < 1e-6
        assert np.max(np.abs(windows.v_n_mps - loop.v_n_mps)) < 1e-9
        assert np.max(np.abs(windows.q_nb_wxyz - loop.q_nb_wxyz)) < 1e-11
        assert np.max(np.abs(windows.v_n_mps - loop.v_n_mps)) > 0  # two different computations
    assert len(args[1]) > 5 * 2000  # several windows (2000 intervals at 100 Hz)


@pytest.mark.parametrize("method", ["windows", "loop"])
def test_a_shorter_record_is_the_start_of_a_longer_one(demo_tactical, method):
    """Cut inside the first window, at its end, inside the second: the common edges agree bit
    for bit (the windows lie on a fixed grid and converge to the last bit)."""
    fine, imu = demo_tactical
    sd = Strapdown(fine.ellipsoid, "free")
    s0 = state_from_truth(fine)
    full = sd.run(s0, imu.t_s[:6001], imu.dtheta_rad[:6000], imu.dv_mps[:6000], method=method)
    for n in (300, 2000, 2001, 4321):
        part = sd.run(s0, imu.t_s[:n + 1], imu.dtheta_rad[:n], imu.dv_mps[:n], method=method)
        for f in ("lat_rad", "lon_rad", "h_m", "v_n_mps", "q_nb_wxyz"):
            np.testing.assert_array_equal(getattr(part, f), getattr(full, f)[:n + 1])


def test_method_auto_and_bad_method(demo_tactical):
    from oins.fusion import strapdown as sdm

    fine, imu = demo_tactical
    sd = Strapdown(fine.ellipsoid, "free")
    s0 = state_from_truth(fine)
    for n in (sdm._LOOP_MAX, sdm._LOOP_MAX + 1):
        args = (s0, imu.t_s[:n + 1], imu.dtheta_rad[:n], imu.dv_mps[:n])
        expected = "loop" if n <= sdm._LOOP_MAX else "windows"
        np.testing.assert_array_equal(sd.run(*args).v_n_mps, sd.run(*args, method=expected).v_n_mps)
    with pytest.raises(ValidationError, match="method"):
        sd.run(*args, method="fast")


def test_segments_reproduce_one_piece(demo_tactical):
    """Segments of every size (loop and windows) chained with segment_carry against one call."""
    from oins.fusion.strapdown import segment_carry

    fine, imu = demo_tactical
    sd = Strapdown(fine.ellipsoid, "free")
    s0 = state_from_truth(fine)
    whole = sd.run(s0, imu.t_s, imu.dtheta_rad, imu.dv_mps)
    carry, state, a = (None, None), s0, 0
    for b in (50, 100, 101, 1500, 1550, 9000, len(imu)):
        sol = sd.run(state, imu.t_s[a:b + 1], imu.dtheta_rad[a:b], imu.dv_mps[a:b], prev_increments=carry[0],
                     prev_state=carry[1])
        carry = segment_carry(sol, imu.dtheta_rad[a:b], imu.dv_mps[a:b])
        state = sol.state(len(sol) - 1)
        last = type(sol)(*(getattr(sol, f)[-1:] for f in ("t_s", "lat_rad", "lon_rad", "h_m", "v_n_mps", "q_nb_wxyz")))
        ref = type(sol)(*(getattr(whole, f)[b:b + 1] for f in ("t_s", "lat_rad", "lon_rad", "h_m", "v_n_mps", "q_nb_wxyz")))
        assert _position_difference_m(last, ref) < 1e-8
        np.testing.assert_allclose(sol.v_n_mps[-1], whole.v_n_mps[b], rtol=0, atol=1e-10)
        a = b
