"""Re-admission of GNSS after a long outage, when the filter's own covariance would refuse it.

After a long GNSS loss the filter coasts on the INS and its aiding; if that coast went wrong
while its covariance stayed small (terrain-referenced radar-altimeter rows that locked onto a
wrong slope: seed-male-jammed, tactical IMU, camera off, seed 1 ended the 30-minute outage
11 km off with a 90 m sigma), the innovation gate rejects every pseudorange of the returning
satellites, epoch after epoch: the filter never recovers although the receiver is fine.

The rule here is the one commercial GNSS/INS units follow in some form: in a window after
GNSS comes back from a gap of at least ``reacquisition_gap_s`` (no pseudorange at all), if

1. the epoch's pseudoranges (or its pseudorange rates) fail the filter's joint innovation
   test (chi-square of ``y^T S^-1 y`` at the gate's false-alarm probability), or the offset
   they agree on is outside the filter's covariance (its common mode, the test the spoofing
   monitor would raise its alarm on), and
2. they agree among themselves: the weighted least-squares fit of position, clock bias and
   inter-system bias (velocity and clock drift) to their innovations leaves residuals inside
   the same chi-square test (RAIM's test), and
3. the integrity monitor has not excluded GNSS (a spoofer that took over without a gap is
   its business, not this rule's),

the filter's position and clock covariance is re-opened around what the satellites say: each
of those states gets the variance ``max(P_ii, dx_i^2 + cov_ii)`` (``dx`` the least-squares
offset, ``cov`` its covariance) and its cross-covariances are cut (the block becomes
diagonal, which keeps ``P`` positive semi-definite). The same is done with the pseudorange
rates for the velocity and the clock drift (each kind on its own test), and the attitude goes back to the alignment's
prior (``initial_tilt_sigma_deg``, ``initial_heading_sigma_deg``) where its variance is
smaller. The integrity monitor's spoofing history is cleared (it was gathered against the
diverged state) and its spoofing alarm held for ``reacquisition_window_s`` while the filter
settles on the satellites it has just trusted (their common-mode innovations are the
filter's own transient then, not evidence). The epoch's update then proceeds as usual, now inside the gate. Each re-opening is an integrity event (``integrity.csv``: event
``filter_diverged``, source ``gnss``, the innovation chi-square and its threshold, action
``reopen_position`` or ``reopen_velocity``).

What this cannot tell apart: a spoofer that starts exactly as the jamming ends, with a
self-consistent false position. Without the camera nothing on board can; with it the
spoofing monitor compares against the vision-aided INS, which is not the case this rule is
for (the vision-aided filter's covariance is honest and admits the true GNSS anyway).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy import stats

from oins.fusion import error_model as em
from oins.fusion.measurements import ICB, ICD, IISB, PseudorangeModel, RangeRateModel, apply_error

log = logging.getLogger(__name__)

#: States re-opened from the pseudoranges / from the pseudorange rates.
POSITION_STATES = (em.IE, em.IN, em.IH, ICB, IISB)
VELOCITY_STATES = (em.IVE, em.IVN, em.IVU, ICD)


def _chi2(dof: int, p: float) -> float:
    return float(stats.chi2.ppf(1.0 - p, dof))


def fit(filt, model, states, p_gate: float) -> dict | None:
    """The offset of ``states`` that the rows of ``model`` agree on, or None.

    Least squares (Gauss-Newton: kilometres off, the lines of sight from the filter's position
    are off by 1e-4 rad) weighted by the rows' noise and the covariance of the other states
    they see (per-satellite biases, the common iono / tropo scales). Returns ``{"cols", "dx",
    "cov", "T", "rows", "kind"}`` (``T`` the rows' joint innovation chi-square against the
    filter), or None when the rows are too few or disagree among themselves (their residual
    fails the chi-square test at ``p_gate``: a fault for the gate, not a filter gone astray).
    """
    y, H, R = model(filt.nominal)
    R_gate = getattr(model, "R_gate", R)
    ok = np.isfinite(y)
    y, H, R_gate = y[ok], H[ok], R_gate[np.ix_(ok, ok)]
    cols = [c for c in states if np.any(H[:, c])]
    n = len(y)
    if n < len(cols) + 2:
        log.debug("fit %s: %d rows for %d states: too few", model.kind, n, len(cols))
        return None
    P = filt.P
    act = filt._act()
    Ha = H[:, act]
    T = float(y @ np.linalg.solve(Ha @ P[np.ix_(act, act)] @ Ha.T + R_gate, y))
    other = np.array([a for a in act if a not in cols], int)
    Ho = H[:, other]
    W = np.linalg.inv(Ho @ P[np.ix_(other, other)] @ Ho.T + R_gate)
    nom = filt.nominal
    dx = np.zeros(len(cols))
    for _ in range(6):
        J = H[:, cols]
        try:
            cov = np.linalg.inv(J.T @ W @ J)
        except np.linalg.LinAlgError:
            return None
        step = cov @ (J.T @ W @ y)
        dx += step
        full = np.zeros(filt.n)
        full[cols] = step
        nom = apply_error(nom, -full)
        y, H, _ = model(nom)
        y, H = y[ok], H[ok]
        if not np.all(np.isfinite(y)):
            return None
        if np.max(np.abs(step[:3])) < 0.01:
            break
    if float(y @ W @ y) > _chi2(n - len(cols), p_gate):
        log.debug("fit %s: the rows disagree (residual chi2 %.1f, %d dof)", model.kind, float(y @ W @ y), n - len(cols))
        return None
    return {"cols": cols, "dx": dx, "cov": cov, "T": T, "rows": n, "kind": model.kind}


def reopen(P, f: dict) -> None:
    """Give each state of fit ``f`` the variance ``max(P_ii, dx_i^2 + cov_ii)`` and cut its
    cross-covariances (in place)."""
    var = np.maximum(np.diag(P)[f["cols"]], f["dx"] ** 2 + np.diag(f["cov"]))
    for c, v in zip(f["cols"], var):
        P[c, :] = 0.0
        P[:, c] = 0.0
        P[c, c] = v


def diverged(P, fits: list, p_gate: float) -> bool:
    """True when the fits say the filter is off: a kind's rows fail the joint innovation test,
    or the offsets of position and velocity together (6 dof, the common mode the spoofing
    monitor tests) lie outside the filter's covariance plus the fits' own."""
    if any(f["T"] > _chi2(f["rows"], p_gate) for f in fits):
        return True
    idx = np.concatenate([f["cols"][:3] for f in fits])
    d = np.concatenate([f["dx"][:3] for f in fits])
    C = P[np.ix_(idx, idx)].copy()
    o = 0
    for f in fits:
        C[o:o + 3, o:o + 3] += f["cov"][:3, :3]
        o += 3
    T_cm = float(d @ np.linalg.solve(C, d))
    log.debug("common mode of %s: chi2 %.1f (%d dof)", "+".join(f["kind"] for f in fits), T_cm, len(d))
    return T_cm > _chi2(len(d), p_gate)


class Reacquisition:
    """The rule of the module docstring, one instance per filter run.

    ``gap_s``: the GNSS gap that arms it; ``window_s``: how long after the gap it stays armed;
    ``p_gate``: the filter's false-alarm probability; ``log``: the run's
    :class:`~oins.fusion.integrity_events.IntegrityLog`; ``attitude_sigma_rad``: the
    alignment's prior (roll, pitch, heading).
    """

    def __init__(self, gap_s: float, window_s: float, p_gate: float, log, attitude_sigma_rad=(0.0, 0.0, 0.0)):
        self.gap_s = float(gap_s)
        self.attitude_sigma_rad = np.asarray(attitude_sigma_rad, float)
        self.window_s = float(window_s)
        self.p_gate = float(p_gate)
        self.log = log
        self._t_last = None
        self._armed_until = -np.inf
        self.count = 0

    def step(self, filt, models, t_s: float, excluded: bool = False) -> bool:
        """Before the epoch's update at ``t_s``; returns True if the covariance was re-opened."""
        pr = next((m for m in models if isinstance(m, PseudorangeModel)), None)
        if pr is None:
            return False
        if self._t_last is not None and t_s - self._t_last >= self.gap_s:
            self._armed_until = t_s + self.window_s
        self._t_last = t_s
        if excluded or t_s > self._armed_until:
            return False
        rate = next((m for m in models if isinstance(m, RangeRateModel)), None)
        fits = [f for f in (fit(filt, pr, POSITION_STATES, self.p_gate),
                            None if rate is None else fit(filt, rate, VELOCITY_STATES, self.p_gate)) if f is not None]
        if not fits or fits[0]["kind"] != "pr" or not diverged(filt.P, fits, self.p_gate):
            return False
        for f in fits:
            reopen(filt.P, f)
        # a coast that went this wrong has its attitude wrong too: back to the alignment's prior
        reopen(filt.P, {"cols": list(np.arange(filt.n)[em.IPHI]), "dx": self.attitude_sigma_rad,
                        "cov": np.zeros((3, 3))})
        self.count += 1
        for f in fits:
            what = "position" if f["kind"] == "pr" else "velocity"
            self.log.add(t_s, "filter_diverged", "gnss", f["T"], _chi2(f["rows"], self.p_gate), f"reopen_{what}")
            log.info("filter: t = %.1f s, GNSS back after a gap: its %d %s rows agree on a %s %.3g off the filter's "
                     "(chi2 %.0f); covariance re-opened", t_s, f["rows"], f["kind"], what,
                     float(np.linalg.norm(f["dx"][:3])), f["T"])
        return True


__all__ = ["Reacquisition", "fit", "reopen", "diverged", "POSITION_STATES", "VELOCITY_STATES"]
