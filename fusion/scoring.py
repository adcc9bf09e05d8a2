"""Scoring of estimates against the simulator's truth: errors of SPP fixes and of navigation
solutions, and the NEES of the filter's covariance.

Only the stages, the benchmarks and the tests import this module; no estimator (filter, SPP,
the front end's prediction) does: they see sensor outputs and their own assumptions only.
"""

from __future__ import annotations

import numpy as np

from oins import earth
from oins.fusion.strapdown import NavSolution
from oins.rotations import C_nb_from_euler, dcm_from_quat, rotvec_from_dcm


def enu_errors(pos_m, truth_pos_m, ellipsoid: earth.Ellipsoid):
    """(N,3) ENU errors of fixes ``pos_m`` (N,3) against ``truth_pos_m`` (N,3), both ECEF."""
    lat, lon, _ = earth.ecef_to_geodetic(truth_pos_m[:, 0], truth_pos_m[:, 1], truth_pos_m[:, 2], ellipsoid)
    C = earth.C_en(lat, lon)
    return np.einsum("nji,nj->ni", C, pos_m - truth_pos_m)


def errors_against_truth(sol: NavSolution, traj, stride: int = 1, ellipsoid: earth.Ellipsoid | None = None):
    """Errors of a solution against the truth (a Trajectory or another NavSolution) at the same epochs.

    ``ellipsoid`` is needed when ``traj`` is a NavSolution (default: ``traj.ellipsoid``).
    ``traj`` must be sampled at the solution's epochs times ``stride`` (i.e.
    ``traj.t_s[::stride]`` == ``sol.t_s`` for the first ``len(sol)`` epochs).

    Returns a dict of arrays: ``east_m``, ``north_m``, ``up_m``, ``v_n_mps`` (K, 3),
    ``attitude_rad`` (K, 3) (small-angle ENU misalignment ``phi``,
    ``C_nb_hat = (I - [phi x]) C_nb``), ``horizontal_m``.
    """
    idx = np.arange(len(sol)) * stride
    lat = traj.lat_rad[idx]
    h = traj.h_m[idx]
    m_m, n_m = earth.radii_of_curvature(lat, ellipsoid or traj.ellipsoid)
    dlon = (sol.lon_rad - traj.lon_rad[idx] + np.pi) % (2 * np.pi) - np.pi
    east = dlon * (n_m + h) * np.cos(lat)
    north = (sol.lat_rad - lat) * (m_m + h)
    C_hat = sol.C_nb
    if hasattr(traj, "roll_rad"):
        C = C_nb_from_euler(traj.roll_rad[idx], traj.pitch_rad[idx], traj.heading_rad[idx])
    else:  # another NavSolution as the reference
        C = dcm_from_quat(traj.q_nb_wxyz[idx])
    phi = -rotvec_from_dcm(np.einsum("kij,klj->kil", C_hat, C))
    return {
        "east_m": east, "north_m": north, "up_m": sol.h_m - h, "v_n_mps": sol.v_n_mps - traj.v_n_mps[idx],
        "attitude_rad": phi, "horizontal_m": np.hypot(east, north),
    }


def nees(err_pos_enu_m, err_v_mps, err_att_rad, P_nees) -> np.ndarray:
    """(N,) normalized estimation error squared of position + velocity + attitude (9 dof)."""
    e = np.column_stack([err_pos_enu_m, err_v_mps, err_att_rad])
    return np.array([float(x @ np.linalg.solve(P, x)) for x, P in zip(e, P_nees)])




def integrated_autocorr_time(x, c: float = 5.0) -> float:
    """Integrated autocorrelation time of the sequence ``x`` (N,), in samples (>= 1):
    ``tau = 1 + 2 sum_{t=1..M} rho(t)``, summed up to the first window ``M >= c tau`` (Sokal's
    automatic windowing), ``rho`` from the FFT. A sequence of N samples holds about N / tau
    independent ones. White noise: 1; an AR(1) of coefficient phi: (1 + phi) / (1 - phi).
    """
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n < 4 or not np.ptp(x) > 0:
        return 1.0
    y = x - x.mean()
    f = np.fft.rfft(y, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    rho = acf / acf[0]
    taus = 2.0 * np.cumsum(rho) - 1.0  # tau estimated with the window M = index
    m = np.arange(n)
    ok = m >= c * taus
    M = int(np.argmax(ok)) if ok.any() else n - 1
    return float(max(taus[M], 1.0))


def mean_chi2_bounds(values, dof: int) -> dict:
    """Two-sided 95 % bounds of the mean of a sequence of chi-square(``dof``) statistics (NEES per
    epoch or per landmark), for N independent samples and for the effective number N / tau of
    a correlated sequence (:func:`integrated_autocorr_time` of the sequence itself):
    ``bounds_95``, ``effective_samples``, ``bounds_95_effective``."""
    from scipy import stats

    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return {}
    n_eff = max(n / integrated_autocorr_time(v), 1.0)
    lo, hi = (float(b) / n for b in stats.chi2.ppf([0.025, 0.975], dof * n))
    lo_e, hi_e = (float(b) / n_eff for b in stats.chi2.ppf([0.025, 0.975], dof * n_eff))
    return {"bounds_95": [lo, hi], "effective_samples": float(n_eff), "bounds_95_effective": [lo_e, hi_e]}


__all__ = ["enu_errors", "errors_against_truth", "nees", "integrated_autocorr_time", "mean_chi2_bounds"]
