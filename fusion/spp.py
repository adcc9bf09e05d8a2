"""Single-point positioning (weighted least squares, GPS + GLONASS) with DOP and RAIM FDE.

Model per satellite i of system s (pseudoranges already corrected for the satellite clock,
ionosphere and troposphere; satellite positions in the receive-time ECEF frame)::

    pr_i = | r_sat_i - x | + b_s + e_i,   e ~ N(0, R)

``R`` is the measurement covariance: diagonal (independent errors) or full (independent
errors plus the common scale errors of the iono / tropo models, see
:func:`oins.sensors.gnss.error_budget.pseudorange_covariance`); the fix is then the
generalised least-squares one.

Assumptions: :func:`spp_track` weights with the receiver's own error budget
(:class:`oins.sensors.gnss.error_budget.PseudorangeErrorBudget`, the ``[gnss] spp_*`` keys:
datasheet one-sigma values of the Klobuchar and tropo model residuals, multipath against
elevation and signal-in-space error) evaluated on receiver outputs only (the code noise it
derives from C/N0, elevation, its own corrections), or with a ``budget`` given to it. It
never reads the simulated error parameters (``[gnss] iono_residual``, ``tropo_residual``,
``multipath_*``, ``sis_sigma_m``) nor the truth; ``raim_pfa`` is its own setting.

Unknowns: ``x`` (ECEF, m) and one clock ``b_s`` (m) per system present (so the GLONASS
clock absorbs the GPS-GLONASS time offset and the receiver's inter-system bias). Gauss-
Newton from the previous fix (or the Earth's centre).

RAIM (residual-based, weighted), two tests sharing the false-alarm budget ``pfa``:
the global test ``T = r^T W r`` (chi-square with ``m - n`` degrees of freedom under no
fault) against its ``1 - pfa/2`` quantile, and data snooping: the largest of Baarda's
standardised residuals ``w_i`` (:func:`w_test`, N(0, 1) each under no fault) against the
two-sided Bonferroni bound ``z(1 - pfa / (4 m))``. Either failing declares a fault
(false-alarm rate <= pfa). The w-test is the most powerful test against one faulty
satellite, which is what lets a 30 m step on a low, noisy satellite be seen; the global
test covers several small faults. Exclusion removes the satellite with the largest ``w_i``
and repeats the fix and both tests (at most ``max_exclusions`` times, while redundancy
remains).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2, norm

from oins import earth
from oins.errors import ValidationError


@dataclass
class EpochFix:
    """One epoch's solution."""

    valid: bool
    pos_m: np.ndarray  #: (3,) ECEF
    clocks_m: dict  #: system id -> clock, m
    used: np.ndarray  #: (m,) bool, satellites in the final fix
    residuals_m: np.ndarray  #: (m,) post-fit residuals of all input satellites (NaN if unusable)
    gdop: float = np.nan
    pdop: float = np.nan
    hdop: float = np.nan
    vdop: float = np.nan
    test_statistic: float = np.nan
    threshold: float = np.nan
    fault_detected: bool = False  #: the test failed on the full set
    excluded: list = field(default_factory=list)  #: indices of excluded satellites
    fault_remaining: bool = False  #: the test still fails after exclusion (or no redundancy to retest)


def _design(sat_pos, x, clocks_idx, n_clk):
    d = sat_pos - x[:3]
    rng = np.linalg.norm(d, axis=1)
    H = np.zeros((len(rng), 3 + n_clk))
    H[:, :3] = -d / rng[:, None]
    H[np.arange(len(rng)), 3 + clocks_idx] = 1.0
    return rng, H


def _as_cov(sigma_or_cov) -> np.ndarray:
    a = np.asarray(sigma_or_cov, dtype=float)
    return np.diag(a**2) if a.ndim == 1 else a


def wls(sat_pos_m, pr_m, cov, system_id, x0=None, max_iter: int = 10, tol_m: float = 1e-4):
    """Weighted (generalised) least-squares fix with measurement covariance ``cov`` (m,m) or sigmas (m,).

    Returns (state (3 + n_clk,), systems (n_clk,), H, residuals, P) or None when singular / too few.
    """
    systems = np.unique(system_id)
    idx = np.searchsorted(systems, system_id)
    n_unk = 3 + len(systems)
    if len(pr_m) < n_unk:
        return None
    x = np.zeros(n_unk)
    if x0 is not None:
        x[:3] = x0
    try:
        W = np.linalg.inv(_as_cov(cov))
    except np.linalg.LinAlgError:
        return None
    for _ in range(max_iter):
        rng, H = _design(sat_pos_m, x, idx, len(systems))
        r = pr_m - (rng + x[3 + idx])
        try:
            dx = np.linalg.solve(H.T @ W @ H, H.T @ W @ r)
        except np.linalg.LinAlgError:
            return None
        x = x + dx
        if np.linalg.norm(dx[:3]) < tol_m:
            break
    rng, H = _design(sat_pos_m, x, idx, len(systems))
    r = pr_m - (rng + x[3 + idx])
    try:
        P = np.linalg.inv(H.T @ W @ H)
    except np.linalg.LinAlgError:
        return None
    return x, systems, H, r, P


def dops(H, pos_m, ellipsoid: earth.Ellipsoid = earth.WGS84):
    """(GDOP, PDOP, HDOP, VDOP) of the unit-weight geometry ``H`` (m, 3 + n_clk) at ``pos_m``."""
    Q = np.linalg.inv(H.T @ H)
    lat, lon, _ = earth.ecef_to_geodetic(*pos_m, ellipsoid)
    C = np.asarray(earth.C_en(lat, lon))
    Qn = C.T @ Q[:3, :3] @ C
    return (float(np.sqrt(np.trace(Q))), float(np.sqrt(np.trace(Qn))), float(np.sqrt(Qn[0, 0] + Qn[1, 1])),
            float(np.sqrt(Qn[2, 2])))


def w_test(H, r, R, P) -> np.ndarray:
    """Baarda's standardised residuals (m,): ``|e_i^T W r| / sqrt(e_i^T W C_r W e_i)``, ``W = R^-1``,
    ``C_r = R - H P H^T`` (the covariance of the post-fit residuals)."""
    W = np.linalg.inv(R)
    Cr = R - H @ P @ H.T
    num = W @ r
    den = np.einsum("ij,jk,ki->i", W, Cr, W)
    return np.abs(num) / np.sqrt(np.maximum(den, 1e-300))


@functools.lru_cache(maxsize=256)
def _chi2_threshold(pfa: float, dof: int) -> float:
    """Global test bound: the ``1 - pfa/2`` quantile of chi-square(dof)."""
    return float(chi2.ppf(1.0 - 0.5 * pfa, dof))


@functools.lru_cache(maxsize=256)
def _w_threshold(pfa: float, m: int) -> float:
    """w-test bound: two-sided Bonferroni ``z(1 - pfa / (4 m))`` for ``m`` satellites."""
    return float(norm.isf(pfa / (4.0 * m)))


def solve_epoch(sat_pos_m, pr_m, cov, system_id, x0=None, raim: bool = True, pfa: float = 1e-4,
                max_exclusions: int = 1, ellipsoid: earth.Ellipsoid = earth.WGS84) -> EpochFix:
    """Fix one epoch from (m,) satellites; NaN pseudoranges are skipped.

    Parameters: sat_pos_m (m,3) ECEF; pr_m (m,) corrected pseudoranges; cov (m,m) their
    covariance, or (m,) 1-sigmas; system_id (m,) int; x0 (3,) a-priori position; pfa the
    false-alarm probability of the chi-square test (per epoch).
    """
    if not 0.0 < pfa < 1.0:
        raise ValidationError("pfa", "a probability in (0, 1)", pfa)
    pr_m = np.asarray(pr_m, dtype=float)
    R_all = _as_cov(cov)
    system_id = np.asarray(system_id)
    m = len(pr_m)
    used = np.isfinite(pr_m) & np.isfinite(np.diag(R_all))
    resid_all = np.full(m, np.nan)
    fix = EpochFix(False, np.full(3, np.nan), {}, used, resid_all)

    def run(mask, x0):
        R = R_all[np.ix_(mask, mask)]
        sol = wls(sat_pos_m[mask], pr_m[mask], R, system_id[mask], x0)
        if sol is None:
            return None
        x, systems, H, r, P = sol
        dof = int(mask.sum()) - H.shape[1]
        T = float(r @ np.linalg.solve(R, r))
        w = w_test(H, r, R, P) if dof > 0 else np.zeros(len(r))
        thr = _chi2_threshold(pfa, dof) if dof > 0 else np.nan
        w_thr = _w_threshold(pfa, len(r))
        failed = dof > 0 and (T > thr or float(w.max()) > w_thr)
        return x, systems, H, r, P, dof, T, thr, w, failed

    out = run(used, x0)
    if out is None:
        return fix
    x, systems, H, r, P, dof, T, thr, w, failed = out
    fix.test_statistic, fix.threshold = T, thr
    if raim and failed:
        fix.fault_detected = True
        for _ in range(max_exclusions):
            if dof < 1:
                break
            worst = np.flatnonzero(used)[int(np.argmax(w))]
            trial = used.copy()
            trial[worst] = False
            out2 = run(trial, x[:3])
            if out2 is None:
                break
            used = trial
            fix.excluded.append(int(worst))
            x, systems, H, r, P, dof, T, thr, w, failed = out2
            if dof > 0 and not failed:
                break
        fix.fault_remaining = not (dof > 0 and not failed)
    fix.valid = True
    fix.pos_m = x[:3]
    fix.clocks_m = {int(s): float(x[3 + k]) for k, s in enumerate(systems)}
    fix.used = used
    resid_all[used] = r
    fix.residuals_m = resid_all
    fix.gdop, fix.pdop, fix.hdop, fix.vdop = dops(H, x[:3], ellipsoid)
    return fix


@dataclass
class SppTrack:
    """SPP over all epochs: arrays (N,...)."""

    t_s: np.ndarray
    valid: np.ndarray
    pos_m: np.ndarray  #: (N,3) ECEF
    n_used: np.ndarray
    pdop: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    fault_detected: np.ndarray
    excluded: list  #: per epoch, list of satellite column indices excluded
    test_statistic: np.ndarray
    threshold: np.ndarray


def spp_track(meas, pfa: float = 1e-4, raim: bool = True, ellipsoid: earth.Ellipsoid | None = None,
              budget=None, progress=None) -> SppTrack:
    """SPP at every epoch of a :class:`oins.sensors.gnss.receiver.GnssMeasurements`.

    Weights: the receiver's own error budget (``meas.budget``), or ``budget``
    (:class:`oins.sensors.gnss.error_budget.PseudorangeErrorBudget`) on the same receiver outputs.
    ``progress``: called with the fraction of epochs solved (0..1).
    """
    ell = ellipsoid or earth.get_ellipsoid(meas.datum)
    n = len(meas.t_s)
    pos = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    n_used = np.zeros(n, dtype=int)
    pdop, hdop, vdop, ts, th = (np.full(n, np.nan) for _ in range(5))
    fd = np.zeros(n, dtype=bool)
    excl = []
    prc = meas.pr_corrected_m
    x0 = None
    for k in range(n):
        if progress is not None and k % max(1, n // 50) == 0:
            progress(k / n)
        ok = meas.tracked[k]
        cols = np.flatnonzero(ok)
        if len(cols) < 4:
            excl.append([])
            continue
        f = solve_epoch(meas.sat_pos_m[k, cols], prc[k, cols], meas.covariance(k, cols, budget), meas.system[cols], x0,
                        raim, pfa, ellipsoid=ell)
        excl.append([int(cols[i]) for i in f.excluded])
        if not f.valid:
            continue
        valid[k] = True
        pos[k] = f.pos_m
        x0 = f.pos_m
        n_used[k] = int(f.used.sum())
        pdop[k], hdop[k], vdop[k] = f.pdop, f.hdop, f.vdop
        fd[k] = f.fault_detected
        ts[k], th[k] = f.test_statistic, f.threshold
    return SppTrack(meas.t_s, valid, pos, n_used, pdop, hdop, vdop, fd, excl, ts, th)
