"""Error-model propagation along a navigation solution, at its own (lower) rate (seed 3.1).

The error model of :mod:`oins.fusion.error_model` is rebuilt at every propagation epoch
from the navigation solution and the mean IMU rates of the interval that follows it;
``Phi`` and ``Qd`` come from :mod:`oins.fusion.discretize`. Used by the free-inertial
stage and benchmark, and by the filter (which owns a :class:`CovariancePropagator`).
"""

from __future__ import annotations

import numpy as np

from oins.fusion import error_model as em
from oins.fusion.discretize import CovariancePropagator, discretize, phi_series


def _epochs(sol, imu, every: int):
    """Yield (i_sol, k0, k1, T, F inputs) for propagation intervals of ``every`` IMU steps.

    ``sol`` must be recorded at every IMU edge (record_every=1) or at multiples of
    ``every`` (then ``sol_stride`` = every / record_every is inferred from the times).
    """
    K = len(imu)
    t = imu.t_s
    # map IMU edge index -> solution index
    rec_stride = int(round((sol.t_s[1] - sol.t_s[0]) / (t[1] - t[0]))) if len(sol) > 1 else 1
    if every % rec_stride:
        raise ValueError("propagation interval must be a multiple of the solution's record interval")
    C_all = sol.C_nb
    for k0 in range(0, K, every):
        k1 = min(K, k0 + every)
        T = float(t[k1] - t[k0])
        i = k0 // rec_stride
        w = imu.dtheta_rad[k0:k1].sum(axis=0) / T
        f = imu.dv_mps[k0:k1].sum(axis=0) / T
        yield i, k1, T, (float(sol.lat_rad[i]), float(sol.h_m[i]), sol.v_n_mps[i], C_all[i], f, w)


def propagate_state(sol, imu, x0, ellipsoid, vertical: str = "external", every: int = 100, **model_kw):
    """Propagate a deterministic error state ``x0`` (21,) along ``sol``; returns (t_s (M,), X (M, 21))."""
    x = np.array(x0, float)
    ts = [float(imu.t_s[0])]
    xs = [x.copy()]
    for _i, k1, T, args in _epochs(sol, imu, every):
        F = em.system_matrix(*args, ellipsoid=ellipsoid, vertical=vertical, **model_kw)
        x = phi_series(F, T) @ x
        ts.append(float(imu.t_s[k1]))
        xs.append(x.copy())
    return np.asarray(ts), np.asarray(xs)


def propagate_covariance(sol, imu, P0, Q, ellipsoid, vertical: str = "external", every: int = 100,
                         method: str = "series", **model_kw):
    """Propagate ``P0`` (21, 21) with noise PSD ``Q`` (12, 12) along ``sol``.

    Returns ``(t_s (M,), sigma (M, 21), propagator)``.
    """
    prop = CovariancePropagator(P0, method)
    ts = [float(imu.t_s[0])]
    sig = [prop.sigma()]
    for _i, k1, T, args in _epochs(sol, imu, every):
        F = em.system_matrix(*args, ellipsoid=ellipsoid, vertical=vertical, **model_kw)
        G = em.noise_matrix(args[3], vertical)
        prop.step(F, G @ Q @ G.T, T)
        ts.append(float(imu.t_s[k1]))
        sig.append(prop.sigma())
    return np.asarray(ts), np.asarray(sig), prop


__all__ = ["propagate_state", "propagate_covariance", "discretize"]
