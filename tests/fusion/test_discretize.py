"""Discretization: eq-38 series against expm, Van Loan against the Qd series, closed forms."""

import math

import numpy as np
import pytest

from oins import earth
from oins.errors import ValidationError
from oins.fusion import error_model as em
from oins.fusion.discretize import (CovariancePropagator, discretize, gamma_series, phi_expm, phi_series,
                                    qd_series, qd_van_loan)
from oins.rotations import C_nb_from_euler
from oins.sensors import imu


def _ins_F_Q(T_heading=0.7):
    lat = math.radians(45.2)
    C = C_nb_from_euler(0.1, 0.05, T_heading)
    F = em.system_matrix(lat, 4000.0, np.array([21.0, 22.0, 0.5]), C, np.array([0.3, 0.2, 9.8]),
                         np.array([1e-3, -2e-3, 5e-3]), earth.PZ90, "free", gyro_bias_tau_s=600.0, accel_bias_tau_s=600.0)
    G = em.noise_matrix(C, "free")
    Q = em.noise_psd(imu.draw_errors("tactical", None))
    return F, G @ Q @ G.T


#: typical error magnitudes per state: Phi entries are compared in these units, row by row
SCALES = np.array([10.0, 10.0, 0.01, 0.01, 1e-5, 1e-5, 1e-5, 1e-6, 1e-6, 1e-6, 1e-4, 1e-4, 1e-4,
                   1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 10.0, 0.01])


def _close_rowwise(A, B, rtol):
    """``A`` within ``rtol`` of ``B`` row by row, in :data:`SCALES` units. The floor of one ulp of
    the whole matrix is the reference's own round-off: expm's error is relative to the matrix
    norm, not to a row (scipy 1.17's expm gives -1.7e-16 where the series has an exact 0)."""
    As, Bs = A * SCALES[None, :], B * SCALES[None, :]
    row = np.max(np.abs(Bs), axis=1)
    floor = np.finfo(float).eps * np.max(np.abs(Bs))
    assert np.all(np.abs(As - Bs) <= rtol * row[:, None] + floor)


@pytest.mark.parametrize("T", [0.01, 1.0, 10.0])
def test_phi_series_matches_expm(T):
    F, _ = _ins_F_Q()
    _close_rowwise(phi_series(F, T), phi_expm(F, T), 1e-12)


@pytest.mark.parametrize("T", [0.01, 1.0, 10.0])
def test_van_loan_matches_series(T):
    F, GQG = _ins_F_Q()
    Phi_v, Qd_v = qd_van_loan(F, GQG, T)
    Qd_s = qd_series(F, GQG, T)
    _close_rowwise(Phi_v, phi_expm(F, T), 1e-9)  # the 42 x 42 block exponential loses a few digits
    scale = np.sqrt(np.outer(np.diag(Qd_v), np.diag(Qd_v)))
    assert np.all(np.abs(Qd_s - Qd_v) <= 1e-9 * scale + 1e-15 * scale.max())  # floor: round-off in noise-free states
    assert np.all(np.linalg.eigvalsh(Qd_s / np.sqrt(np.outer(np.diag(Qd_s), np.diag(Qd_s)) + 1e-300)) > -1e-9)


def test_scalar_closed_forms():
    a, q, T = -0.3, 2.0, 1.7
    F = np.array([[a]])
    assert phi_series(F, T)[0, 0] == pytest.approx(math.exp(a * T), rel=1e-14)
    # Qd = q (exp(2aT) - 1) / (2a)
    assert qd_series(F, np.array([[q]]), T)[0, 0] == pytest.approx(q * (math.exp(2 * a * T) - 1) / (2 * a), rel=1e-13)
    assert qd_van_loan(F, np.array([[q]]), T)[1][0, 0] == pytest.approx(q * (math.exp(2 * a * T) - 1) / (2 * a), rel=1e-12)
    # double integrator: Qd = q [[T^3/3, T^2/2], [T^2/2, T]]
    F2 = np.array([[0.0, 1.0], [0.0, 0.0]])
    Q2 = np.diag([0.0, q])
    expect = q * np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
    np.testing.assert_allclose(qd_series(F2, Q2, T), expect, rtol=1e-14)
    np.testing.assert_allclose(qd_van_loan(F2, Q2, T)[1], expect, rtol=1e-12)
    # Gamma = int_0^T Phi ds G
    np.testing.assert_allclose(gamma_series(F2, np.array([[0.0], [1.0]]), T), [[T**2 / 2], [T]], rtol=1e-14)


def test_propagator_multi_rate_consistency():
    """Ten steps of 0.1 s equal one step of 1 s for a constant F (the step is recomputed every tick)."""
    F, GQG = _ins_F_Q()
    P0 = np.diag(np.linspace(1.0, 2.0, 21) ** 2 * 1e-6)
    a = CovariancePropagator(P0, "series")
    for _ in range(10):
        a.step(F, GQG, 0.1)
    b = CovariancePropagator(P0, "expm")
    b.step(F, GQG, 1.0)
    scale = np.sqrt(np.outer(np.diag(b.P), np.diag(b.P)))
    assert np.all(np.abs(a.P - b.P) <= 1e-9 * scale)
    assert a.t_s == pytest.approx(1.0)
    np.testing.assert_array_equal(a.P, a.P.T)


def test_bad_arguments():
    with pytest.raises(ValidationError):
        phi_series(np.zeros((2, 3)), 1.0)
    with pytest.raises(ValidationError):
        phi_series(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValidationError):
        discretize(np.zeros((2, 2)), np.zeros((2, 2)), 1.0, "euler")
    with pytest.raises(ValidationError):
        CovariancePropagator(-np.eye(2))


# --- filterpy as the oracle ------------------------------------------------------------------

def _stable_system(n, k, seed):
    """A random stable (n, n) F (eigenvalues' real parts <= -0.05) and G G^T of a random (n, k) G."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    F = A - (np.max(np.linalg.eigvals(A).real) + 0.05 + rng.uniform(0.0, 0.5)) * np.eye(n)
    G = rng.normal(size=(n, k)) * rng.uniform(0.1, 2.0)
    return F, G


@pytest.mark.parametrize("n,k,seed", [(1, 1, 0), (2, 1, 1), (3, 2, 2), (5, 3, 3), (8, 8, 4)])
@pytest.mark.parametrize("FT", [0.01, 0.3, 1.0, 5.0])
def test_discretization_matches_filterpy_van_loan(n, k, seed, FT):
    """filterpy.common.van_loan_discretization (x' = F x + G u, u unit white noise) against every
    method of oins.fusion.discretize on small random stable systems, the step T such that
    ||F T||_2 = FT (the series of eq 38 where they apply, ||F T|| <= 1: the filter's steps are
    ||F T|| ~ 1e-2)."""
    from filterpy.common import van_loan_discretization
    from filterpy.kalman import KalmanFilter

    F, G = _stable_system(n, k, seed)
    T = FT / np.linalg.norm(F, 2)
    GQG = G @ G.T
    phi_ref, Q_ref = van_loan_discretization(F, G, T)
    series = FT <= 1.0
    phis = [phi_expm(F, T), qd_van_loan(F, GQG, T)[0], discretize(F, GQG, T, "expm")[0]]
    Qs = [qd_van_loan(F, GQG, T)[1], discretize(F, GQG, T, "expm")[1]]
    if series:
        phis += [phi_series(F, T), discretize(F, GQG, T, "series")[0]]
        Qs += [qd_series(F, GQG, T), discretize(F, GQG, T, "series")[1]]
    for phi in phis:
        np.testing.assert_allclose(phi, phi_ref, rtol=0, atol=1e-12 * np.abs(phi_ref).max())
    for Q in Qs:  # (filterpy's Q is not symmetrized: compare with its symmetric part)
        np.testing.assert_allclose(Q, 0.5 * (Q_ref + Q_ref.T), rtol=0, atol=1e-12 * np.abs(Q_ref).max())
    # one covariance step is filterpy's predict with that Phi and Qd
    P0 = np.atleast_2d(np.cov(np.random.default_rng(seed + 100).normal(size=(n, 3 * n + 2))))
    for method in ("series", "expm") if series else ("expm",):
        kf = KalmanFilter(dim_x=n, dim_z=1)
        kf.P = P0.copy()
        kf.predict(F=phi_ref, Q=Q_ref)
        prop = CovariancePropagator(P0, method)
        prop.step(F, GQG, T)
        np.testing.assert_allclose(prop.P, kf.P, rtol=0, atol=1e-12 * np.abs(kf.P).max())


def test_series_refuse_a_step_they_cannot_sum():
    """||F T|| = 50: 30 terms of the series are nowhere near converged; they raise instead of
    returning a wrong Phi (the expm method is then the one to use)."""
    F, G = _stable_system(3, 2, 7)
    T = 50.0 / np.linalg.norm(F, 2)
    for f in (lambda: phi_series(F, T), lambda: qd_series(F, G @ G.T, T), lambda: gamma_series(F, G, T),
              lambda: discretize(F, G @ G.T, T, "series")):
        with pytest.raises(ValidationError, match="series converges"):
            f()
    assert np.all(np.isfinite(discretize(F, G @ G.T, T, "expm")[1]))


@pytest.mark.parametrize("T", [0.1, 1.0, 7.0])
def test_kinematic_chains_match_filterpy_closed_forms(T):
    """Continuous white noise on the last derivative of a 2-, 3-, 4-state kinematic chain:
    filterpy's Q_continuous_white_noise closed forms; the piecewise-constant noise of the
    2-state chain: Gamma Gamma^T = Q_discrete_white_noise (Gamma from gamma_series)."""
    from filterpy.common import Q_continuous_white_noise, Q_discrete_white_noise

    q = 0.37
    for dim in (2, 3, 4):
        F = np.diag(np.ones(dim - 1), 1)
        GQG = np.zeros((dim, dim))
        GQG[-1, -1] = q
        ref = Q_continuous_white_noise(dim, T, q)
        np.testing.assert_allclose(qd_series(F, GQG, T), ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())
        np.testing.assert_allclose(qd_van_loan(F, GQG, T)[1], ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    F2 = np.array([[0.0, 1.0], [0.0, 0.0]])
    Gamma = gamma_series(F2, np.array([[0.0], [1.0]]), T)
    np.testing.assert_allclose(Gamma @ Gamma.T * q, Q_discrete_white_noise(2, T, q), rtol=1e-13)
