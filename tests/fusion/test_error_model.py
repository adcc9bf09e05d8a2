"""INS error model: analytic F against finite differences of the nonlinear mechanization,
and the linear model's prediction against (erroneous - ideal) strapdown runs."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from oins import earth
from oins.fusion import error_model as em
from oins.fusion.propagation import propagate_covariance, propagate_state
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import Strapdown, mechanization_rhs, state_from_truth
from oins.rotations import C_nb_from_euler
from oins.sensors import imu

# ---------------------------------------------------------------- finite differences


def _errors(yh, y, ell):
    """Error vector (21,) of y_hat against y (navigation part; sensor part zero)."""
    lat, lon, h, v, C = y
    lath, lonh, hh, vh, Ch = yh
    m, n = earth.radii_of_curvature(lat, ell)
    e = np.zeros(em.N_STATES)
    e[em.IE] = (lonh - lon) * (n + h) * np.cos(lat)
    e[em.IN] = (lath - lat) * (m + h)
    e[em.IH] = hh - h
    e[em.IV3] = vh - v
    A = Ch @ C.T  # = I - [phi x] to first order
    e[em.IPHI] = -0.5 * np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])
    return e


def _perturb(y, x, ell):
    lat, lon, h, v, C = y
    m, n = earth.radii_of_curvature(lat, ell)
    Ch = Rotation.from_rotvec(-x[em.IPHI]).as_matrix() @ C
    return (lat + x[em.IN] / (m + h), lon + x[em.IE] / ((n + h) * np.cos(lat)), h + x[em.IH], v + x[em.IV3], Ch)


def _step(y, d, tau):
    return tuple(a + tau * b for a, b in zip(y, d))


def error_rate(y, x, fb, wb, ell, vertical, tau=0.5):
    """d/dt of the error vector when the computed solution carries the error ``x`` (nonlinear)."""
    yh = _perturb(y, x, ell)
    fbh = (1.0 + x[em.IKA]) * fb + x[em.IBA]
    wbh = (1.0 + x[em.IKG]) * wb + x[em.IBG]
    d = mechanization_rhs(*y, fb, wb, ell)
    dh = list(mechanization_rhs(*yh, fbh, wbh, ell))
    if vertical == "external":  # h and v_U from outside: their errors stay constant
        dh[2] = d[2]
        dh[3] = np.array([dh[3][0], dh[3][1], d[3][2]])
    return (_errors(_step(yh, dh, tau), _step(y, d, tau), ell) - _errors(_step(yh, dh, -tau), _step(y, d, -tau), ell)) / (2 * tau)


#: typical error magnitudes per state (finite-difference steps and tolerance scales)
SCALES = np.array([10.0, 10.0, 0.01, 0.01, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
                   1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 10.0, 0.01])


def fd_system_matrix(y, fb, wb, ell, vertical):
    J = np.zeros((em.N_STATES, em.N_STATES))
    for j in range(em.N_STATES):
        dx = np.zeros(em.N_STATES)
        dx[j] = SCALES[j]
        J[:, j] = (error_rate(y, dx, fb, wb, ell, vertical) - error_rate(y, -dx, fb, wb, ell, vertical)) / (2 * SCALES[j])
    return J


POINTS = [
    # lat deg, h m, v_n, (roll, pitch, heading) rad, f_b, omega_b, ellipsoid
    (45.3, 4000.0, [20.0, 25.0, 3.0], (0.2, 0.1, 0.7), [0.5, 1.0, 9.8], [0.01, -0.02, 0.05], earth.PZ90),
    (-33.0, 150.0, [-60.0, 10.0, -2.0], (-0.25, -0.05, 3.0), [-1.0, 0.3, 9.6], [-0.03, 0.002, -0.08], earth.WGS84),
    (71.0, 11000.0, [230.0, -120.0, 0.0], (0.0, 0.0, 2.1), [0.0, 0.0, 9.75], [0.0, 0.0, 0.0], earth.WGS84),
]


@pytest.mark.parametrize("vertical", ["free", "external", "baro"])
@pytest.mark.parametrize("point", range(len(POINTS)))
def test_F_matches_finite_differences_of_mechanization(point, vertical):
    lat_deg, h, v, eul, fb, wb, ell = POINTS[point]
    y = (math.radians(lat_deg), 0.8, h, np.array(v), C_nb_from_euler(*eul))
    fb, wb = np.array(fb), np.array(wb)
    F = em.system_matrix(y[0], h, y[3], y[4], fb, wb, ell, vertical if vertical != "baro" else "free")
    J = fd_system_matrix(y, fb, wb, ell, "free" if vertical == "baro" else vertical)
    # each entry, weighted by its state's typical size, within 1e-5 of the row's largest term
    row = np.maximum(np.max(np.abs(J) * SCALES[None, :], axis=1), 1e-9)  # rows that are zero: FD round-off only
    dev = np.abs(F - J) * SCALES[None, :]
    assert np.all(dev <= 1e-5 * row[:, None]), np.argwhere(dev > 1e-5 * row[:, None])
    # and every non-negligible entry to 1e-4 relative
    big = np.abs(J) * SCALES[None, :] > 1e-3 * row[:, None]
    np.testing.assert_allclose(F[big], J[big], rtol=1e-4)
    if vertical == "baro":
        Fb = em.system_matrix(y[0], h, y[3], y[4], fb, wb, ell, "baro", baro_gains=(0.02, 3e-4))
        D = Fb - F
        assert D[em.IH, em.IH] == -0.02 and D[em.IVU, em.IH] == -3e-4
        D[em.IH, em.IH] = D[em.IVU, em.IH] = 0
        assert not np.any(D)


def test_structure_and_B():
    lat_deg, h, v, eul, fb, wb, ell = POINTS[0]
    C = C_nb_from_euler(*eul)
    F = em.system_matrix(math.radians(lat_deg), h, v, C, fb, wb, ell, "external")
    assert F.shape == (21, 21)
    assert not np.any(F[em.IH]) and not np.any(F[em.IVU])
    B = em.control_matrix(F)
    assert B.shape == (19, 2)
    # dv_N' gets -2 (omega_ie_E ... ) Coriolis from dv_U: -(2 w_ie + w_en) x dv -> row N, col U = +(2 w_ie_E + w_en_E)
    rm = earth.radii_of_curvature(math.radians(lat_deg), ell)[0] + h
    assert B[em.IVN, 1] == pytest.approx(-v[1] / rm, rel=1e-12)
    np.testing.assert_array_equal(F[em.IPHI, em.IBG], -C)
    # the seed's eq 11 entries, corrected (its [F]_{3,6} twice -> [F]_{3,6}, [F]_{3,7}) and with phi = -(alpha, beta, gamma)
    f_n = C @ np.asarray(fb)
    assert F[em.IVE, 5] == pytest.approx(-f_n[2]) and F[em.IVE, 6] == pytest.approx(f_n[1])
    assert F[em.IVN, 4] == pytest.approx(f_n[2]) and F[em.IVN, 6] == pytest.approx(-f_n[0])
    # gyro scale factors act in the attitude rows (the seed writes them in the bias rows 8-10)
    np.testing.assert_allclose(F[em.IPHI, em.IKG], -C * np.asarray(wb)[None, :])
    assert not np.any(F[em.IBG]) and not np.any(F[em.IKG])
    np.testing.assert_array_equal(F[em.IV3[:2]][:, em.IBA], C[:2])
    G = em.noise_matrix(C, "external")
    assert G.shape == (21, 12) and not np.any(G[em.IVU])
    # white sensor noise enters exactly where the (finite-difference checked) bias columns of F do
    for vertical in ("free", "external"):
        F = em.system_matrix(math.radians(lat_deg), h, v, C, fb, wb, ell, vertical)
        G = em.noise_matrix(C, vertical)
        np.testing.assert_array_equal(G[:, 0:3], F[:, em.IBG])
        np.testing.assert_array_equal(G[:, 3:6], F[:, em.IBA])


def test_schuler_and_foucault_frequencies_of_F():
    lat = math.radians(45.0)
    g = float(earth.gravity_somigliana(lat, 0.0))
    F = em.system_matrix(lat, 0.0, np.zeros(3), np.eye(3), np.array([0, 0, g]), earth.omega_ie_n(lat), earth.WGS84, "external")
    A = F[:7, :7]
    w = np.abs(np.linalg.eigvals(A).imag)
    m, n = earth.radii_of_curvature(lat)
    ws = math.sqrt(g / math.sqrt(m * n))
    # Schuler frequency split by the Foucault rate: w_s +- omega sin(lat)
    wf = earth.WGS84.omega_ie_radps * math.sin(lat)
    assert np.min(np.abs(w - (ws + wf))) / ws < 2e-3
    assert np.min(np.abs(w - (ws - wf))) / ws < 2e-3
    assert np.min(np.abs(w - earth.WGS84.omega_ie_radps)) / earth.WGS84.omega_ie_radps < 1e-2


# ---------------------------------------------------------------- linearization on seed-male


@pytest.fixture(scope="module")
def seed_30min(seed_male_truth_x2, seed_male_ideal_imu):
    fine = seed_male_truth_x2
    k = 180000  # 30 min at 100 Hz
    d = imu.ImuData(seed_male_ideal_imu.t_s[: k + 1], seed_male_ideal_imu.dtheta_rad[:k], seed_male_ideal_imu.dv_mps[:k])
    h, vu = fine.h_m[: 2 * k + 1 : 2], fine.v_n_mps[: 2 * k + 1 : 2, 2]
    sd = Strapdown(fine.ellipsoid, "external")
    s0 = state_from_truth(fine)
    ideal = sd.run(s0, d.t_s, d.dtheta_rad, d.dv_mps, h, vu)
    return fine, d, sd, s0, h, vu, ideal


@pytest.mark.parametrize("grade", ["navigation", "tactical", "mems"])
def test_error_model_predicts_strapdown_error_growth(seed_30min, grade):
    """Biases and scale factors at +1 sigma of the grade on every axis (``draw_errors(grade, None)``).

    Known limit: for MEMS, sign patterns that drive the heading error to ~10 deg in 30 min
    miss by 11-12 % (the second-order tilt-heading term 0.5 phi_U phi_h g is ~8 % of the
    first-order one there); this pattern (heading error ~4 deg) stays at ~2 %.
    """
    fine, d, sd, s0, h, vu, ideal = seed_30min
    g = imu.draw_errors(grade, None)
    errs = imu.ImuErrors(gyro_bias_radps=g.gyro_bias_radps, gyro_scale=g.gyro_scale,
                         accel_bias_mps2=g.accel_bias_mps2, accel_scale=g.accel_scale)
    bad = imu.apply_errors(d.t_s, d.dtheta_rad, d.dv_mps, errs)
    sol = sd.run(s0, bad.t_s, bad.dtheta_rad, bad.dv_mps, h, vu, record_every=100)
    ref_idx = np.arange(len(sol)) * 100
    ref = type(ideal)(ideal.t_s[ref_idx], ideal.lat_rad[ref_idx], ideal.lon_rad[ref_idx], ideal.h_m[ref_idx],
                      ideal.v_n_mps[ref_idx], ideal.q_nb_wxyz[ref_idx])
    act = errors_against_truth(sol, ref, 1, fine.ellipsoid)
    ts, X = propagate_state(ideal, d, em.state_from_imu_errors(errs), fine.ellipsoid, "external", every=100)
    np.testing.assert_allclose(ts, sol.t_s, atol=1e-9)
    pos_a = np.column_stack([act["east_m"], act["north_m"]])
    vel_a = act["v_n_mps"][:, :2]
    pos_p, vel_p = X[:, :2], X[:, 2:4]
    # horizontal position and velocity error vectors within 10 % over the 30 min
    for a, p in ((pos_a, pos_p), (vel_a, vel_p)):
        assert np.linalg.norm(a[-1]) > 0
        rel = np.linalg.norm(p - a, axis=1).max() / np.linalg.norm(a, axis=1).max()
        assert rel < 0.10
        assert np.linalg.norm(p[-1] - a[-1]) < 0.10 * np.linalg.norm(a[-1])
    if grade == "navigation":  # small errors: every component to 1 %
        for a, p in ((pos_a, pos_p), (vel_a, vel_p)):
            assert np.all(np.abs(p - a).max(axis=0) < 0.01 * np.abs(a).max(axis=0))


def test_covariance_propagation_bounds_and_grows(seed_30min):
    fine, d, sd, s0, h, vu, ideal = seed_30min
    e = imu.draw_errors("tactical", None)
    P0 = np.diag(np.r_[np.zeros(4), np.full(3, 1e-4) ** 2, e.gyro_bias_radps**2, e.gyro_scale**2,
                       e.accel_bias_mps2**2, e.accel_scale**2, 0, 0])
    ts, sig, prop = propagate_covariance(ideal, d, P0, em.noise_psd(e), fine.ellipsoid, "external", every=100)
    assert len(ts) == 1801
    assert np.all(np.linalg.eigvalsh(prop.P) > -1e-9 * np.max(np.diag(prop.P)))
    assert sig[-1, em.IE] > sig[600, em.IE] > 0


def _measured(fb, wb, m6):
    """Specific force and rate an IMU with misalignment ``m6`` (gyro, accel; rad) reports, by the
    simulator's own sensor model (oins.sensors.imu.apply_errors), over a 1 s interval."""
    errs = imu.ImuErrors(gyro_misalignment_rad=np.asarray(m6[:3], float), accel_misalignment_rad=np.asarray(m6[3:], float))
    out = imu.apply_errors(np.array([0.0, 1.0]), np.asarray(wb, float)[None, :], np.asarray(fb, float)[None, :], errs)
    return out.dv_mps[0], out.dtheta_rad[0]


@pytest.mark.parametrize("point", range(len(POINTS)))
def test_misalignment_columns_match_finite_differences(point):
    """The misalignment states' columns of F (the ``misalign`` block of the filter) against finite
    differences of the mechanization fed with what the simulator's misaligned IMU reports."""
    lat_deg, h, v, eul, fb, wb, ell = POINTS[point]
    y = (math.radians(lat_deg), 0.8, h, np.array(v), C_nb_from_euler(*eul))
    fb, wb = np.array(fb), np.array(wb)
    d = mechanization_rhs(*y, fb, wb, ell)

    def rate(m6, tau=0.5):
        fbh, wbh = _measured(fb, wb, m6)
        dh = mechanization_rhs(*y, fbh, wbh, ell)
        return (_errors(_step(y, dh, tau), _step(y, d, tau), ell) - _errors(_step(y, dh, -tau), _step(y, d, -tau), ell)) / (2 * tau)

    step = 1e-4
    J = np.zeros((em.N_STATES, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = step
        J[:, j] = (rate(e) - rate(-e)) / (2 * step)
    F = np.zeros((em.N_STATES, 6))
    F[em.IPHI, :3] = em.misalignment_columns(y[4], wb, "gyro")
    F[em.IV3, 3:] = em.misalignment_columns(y[4], fb, "accel")
    scale = max(np.abs(J).max(), 1e-12)
    np.testing.assert_allclose(F, J, atol=1e-6 * scale, rtol=1e-5)
    assert np.abs(F[em.IV3, 3:]).max() > 1.0  # g-sized: the test sees the accelerometer columns


def test_misalignment_columns_refuse_unknown_sensor():
    from oins.errors import ValidationError

    with pytest.raises(ValidationError):
        em.misalignment_columns(np.eye(3), np.zeros(3), "magnetometer")
