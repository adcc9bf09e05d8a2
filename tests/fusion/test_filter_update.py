"""The filter's gated Joseph update (ErrorStateFilter.update) against filterpy's KalmanFilter.update.

filterpy 2.0 updates with Joseph's form, ``P = (I - K H) P (I - K H)^T + K R K^T``, ``K = P
H^T S^-1``, ``x = x + K (z - H x)``. The error-state filter's residual is predicted minus
measured, ``y = H dx + v`` for ``dx = computed - true``, and its prior ``dx`` is zero: the
same update with ``x = 0`` and ``z = y``. The models are the filter's own (pseudoranges,
range rates, baro) on a nominal state with per-satellite states, some of them not in use
(decoupled, zero rows of ``P``): the update must act on the states in use only.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import linalg

from oins import earth
from oins.fusion.filter import ErrorStateFilter
from oins.fusion.measurements import N_X, BaroHeightModel, Nominal, PseudorangeModel, RangeRateModel
from oins.fusion.strapdown import NavState
from oins.rotations import C_nb_from_euler, quat_from_dcm

S_SATS = 10


def _setup(seed, gate_probability):
    rng = np.random.default_rng(seed)
    C = C_nb_from_euler(0.1, 0.05, 0.7)
    nav = NavState(math.radians(45.2), math.radians(45.3), 4000.0, np.array([20.0, 25.0, 3.0]), quat_from_dcm(C))
    nom = Nominal(nav, earth.WGS84, 1000.0, 5.0, 15.0, -130.0, 0.05, -0.02, sat_bias_m=np.zeros(S_SATS))
    cols = np.sort(rng.choice(S_SATS, size=7, replace=False))  # satellites in use
    act = np.concatenate([np.arange(N_X), N_X + cols])
    # a random prior covariance on the states in use (sigmas of very different sizes), zero elsewhere
    n = len(act)
    L = rng.normal(size=(n, n)) * np.exp(rng.uniform(-6, 3, n))[:, None]
    P0 = np.zeros((N_X + S_SATS, N_X + S_SATS))
    P0[np.ix_(act, act)] = L @ L.T + np.diag(np.exp(rng.uniform(-10, 2, n)))
    filt = ErrorStateFilter(nom, np.diag(np.diag(P0)), np.eye(12) * 1e-8, (1e-2, 1e-4), 1e-6, 1e-2, gate_probability)
    for c in cols:  # start the satellites' states, then give the filter the correlated prior
        filt.reset_satellite(c, 1.0)
    assert np.array_equal(np.flatnonzero(filt.active), act)
    filt.P = P0.copy()
    r, _, _ = nom.ecef()
    up = r / np.linalg.norm(r)
    d = rng.normal(size=(len(cols), 3)) + 1.5 * up
    d /= np.linalg.norm(d, axis=1)[:, None]
    sat = r + 2.2e7 * d
    glo = np.arange(len(cols)) % 3 == 0
    pr = PseudorangeModel(sat, np.linalg.norm(sat - r, axis=1) + 1000.0 + rng.normal(size=len(cols)) * 3.0, glo,
                          np.diag(rng.uniform(1.0, 9.0, len(cols))), rng.uniform(2, 20, len(cols)),
                          rng.uniform(2, 10, len(cols)), sat_cols=cols)
    vel = rng.normal(size=(len(cols), 3)) * 3000.0
    rr = RangeRateModel(sat, vel, rng.normal(size=len(cols)), np.diag(rng.uniform(0.01, 0.1, len(cols))))
    baro = BaroHeightModel(3870.0 + rng.normal(), 1.0)
    models = [pr, rr, baro]
    # measurements consistent with the prior: residual = H dx + v, dx ~ N(0, P0), v ~ N(0, R)
    dx = np.zeros(filt.n)
    dx[act] = np.linalg.cholesky(P0[np.ix_(act, act)]) @ rng.normal(size=n)
    for m in models:
        _, H, R = m(nom)
        m.z[:] = m.predict(nom) - (H @ dx + np.linalg.cholesky(R) @ rng.normal(size=len(m.z)))
    return filt, act, models


def _stacked(filt, models):
    """(residual, H, R) of all the models' rows on the filter's nominal state."""
    blocks = [m(filt.nominal) for m in models]
    return (np.concatenate([b[0] for b in blocks]), np.vstack([b[1] for b in blocks]),
            linalg.block_diag(*[b[2] for b in blocks]))


def _close(a, b, rel=1e-9):
    """Equal up to ``rel`` times the largest entry (the states are normalized by their prior sigmas)."""
    np.testing.assert_allclose(a, b, rtol=0, atol=rel * np.abs(b).max())


def _filterpy_update(P, y, H, R):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=P.shape[0], dim_z=len(y))
    kf.x = np.zeros((P.shape[0], 1))
    kf.P = P.copy()
    kf.update(y.reshape(-1, 1), R=R, H=H)
    return kf


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joseph_update_matches_filterpy(seed):
    """Gate off (false-alarm probability 1e-300: thresholds infinite): the update alone."""
    filt, act, models = _setup(seed, 1e-300)
    P_prior = filt.P.copy()
    y, H, R = _stacked(filt, models)
    dx, info = filt.update(models)
    kf = _filterpy_update(P_prior[np.ix_(act, act)], y, H[:, act], R)
    assert not info.rejected and info.dof == len(y)
    assert info.used == {"pr": 7, "rate": 7, "baro": 1}
    scale = np.sqrt(np.diag(P_prior)[act])
    _close(dx[act] / scale, kf.x.ravel() / scale)
    off = np.setdiff1d(np.arange(filt.n), act)
    assert np.all(dx[off] == 0.0) and np.all(filt.P[off] == 0.0) and np.all(filt.P[:, off] == 0.0)
    _close(filt.P[np.ix_(act, act)] / np.outer(scale, scale), kf.P / np.outer(scale, scale))
    assert info.test_statistic == pytest.approx(float(kf.y.ravel() @ np.linalg.solve(kf.S, kf.y.ravel())), rel=1e-9)
    # the posterior is smaller than the prior on the observed directions
    assert np.all(np.diag(filt.P)[act] <= np.diag(P_prior)[act] * (1 + 1e-12))


def test_gated_update_is_filterpys_on_the_rows_kept():
    """A 500 m error on one pseudorange: the gate (pfa 1e-3) drops that row; the update is
    filterpy's on the remaining rows."""
    filt, act, models = _setup(3, 1e-3)
    models[0].z[2] -= 500.0
    P_prior = filt.P.copy()
    y, H, R = _stacked(filt, models)
    dx, info = filt.update(models)
    assert [(k, i) for k, i, _ in info.rejected] == [("pr", 2)]
    keep = np.delete(np.arange(len(y)), 2)
    kf = _filterpy_update(P_prior[np.ix_(act, act)], y[keep], H[np.ix_(keep, act)], R[np.ix_(keep, keep)])
    scale = np.sqrt(np.diag(P_prior)[act])
    _close(dx[act] / scale, kf.x.ravel() / scale)
    _close(filt.P[np.ix_(act, act)] / np.outer(scale, scale), kf.P / np.outer(scale, scale))
