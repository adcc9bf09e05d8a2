"""GNSS integrity monitor of the tightly coupled filter: wave-structure errors, spoofing, jamming,
protection levels.

Estimating code: it sees the receiver's outputs (pseudoranges, rates, C/N0, elevations,
tracking states), the filter's state and covariance and its own configured assumptions
(``[filter]``), never the simulator's fault list or truth. Every decision is one
:class:`oins.fusion.integrity_events.IntegrityEvent` in the run's
:class:`~oins.fusion.integrity_events.IntegrityLog`; scoring against the injected faults is
:mod:`oins.fusion.integrity_scoring`.

Tests (each epoch, on the GNSS rows before the update; ``y`` the innovations, predicted minus
measured, ``S = H P H^T + R`` their covariance with the single-epoch ``R`` of the gate):

Wave-structure errors (seed eq 19-23)
    For every satellite the normalized innovations of its rows that passed the gate (Baarda's
    ``w_i = (S^-1 y)_i / sqrt((S^-1)_ii)``, N(0, 1) under H0 with the parts common to all
    satellites, e.g. the clock, explained by ``S``) are kept over a window of ``n`` epochs
    (``wave_window_s``). The test is on the pseudorange-rate rows, whose tracking noise is white
    (an optimal filter's innovations then are): ``T_i = (sum w_rate / sqrt(n))^2``, chi-square
    with 1 dof, alarm at ``T_i > chi2_1^-1(1 - wave_false_alarm)`` (a ramp ``e1`` of the error
    is a bias ``e1`` on the rate). The pseudorange rows' sum is not tested: multipath and the
    slow errors make it correlated over tens of seconds, so its variance is not ``n``. An alarm
    gives the satellite three states (error, rate, acceleration: ``e = e0 + e1 t + e2 t^2 / 2``;
    block ``wave`` of :mod:`oins.fusion.measurements`; the error state takes over the
    satellite's Gauss-Markov state), at most ``min(max_wave_satellites, m - 4)`` at once (``m``
    satellites tracked). An alarm on a satellite that has its states already, or its pseudorange
    rejected by the gate at 3 epochs running, means its error changed its law (the seed's
    switching at unknown times, e.g. the end of a ramp): the slot's covariance restarts. A
    slot is released when its rate and acceleration are consistent with zero (chi-square 2 dof)
    with a rate 1-sigma below ``wave_recovered_rate_mps``, for a whole window; the satellite's
    Gauss-Markov state then restarts with a sigma covering both zero and the last estimated error.

Spoofing (coherent counterfeit)
    The innovations are fitted by the common-mode model ``y = G theta + r`` (``G`` the columns
    of ``H`` for position, velocity, clock bias, drift, GLONASS bias) by weighted least squares
    with ``S^-1``; rows whose standardized post-fit residual exceeds the gate's threshold are
    removed one at a time (a single bad satellite is RAIM's business, not a spoofer). Under H0
    ``theta_pv`` (position and velocity, 6) is ``N(0, C)``, ``C = ((G^T S^-1 G)^-1)_pv``: a
    counterfeit that moves every signal consistently shows as a GNSS solution inconsistent with
    the INS + camera + altimeters prediction. Tests: ``T_1 = theta^T C^-1 theta`` of the epoch
    and ``T_W`` of the mean over ``spoofing_window_s``, each against
    ``chi2_6^-1(1 - spoofing_false_alarm / 2)``. The mean's covariance is not ``sum C_k / n^2``:
    the multipath left in the pseudorange rows is correlated over ``multipath_tau_s`` (the
    filter's assumption, as its ``multipath_*`` sigmas), longer than the window, so the epochs'
    fits share it: ``(sum_jk A_j D_jk A_k^T) / n^2`` with ``A_k`` the fit's gain on its rows,
    ``D_jk`` the rows' covariance across epochs (``S_k`` on the diagonal, ``exp(-|t_j - t_k| /
    tau) s_a s_b`` between the pseudoranges of one satellite). Taken as independent, the whole
    seed route's ``T_W`` averaged 7.5 for 6 dof (``T_1`` 5.3) and crossed its threshold once
    (seed 3, 2989 s) with nothing spoofed. On an alarm every GNSS row is excluded
    (the filter coasts on the INS and its other aiding) until both tests pass for
    ``spoofing_readmit_s`` running.

Jamming
    The receiver's C/N0 of each tracked satellite against the nominal C/N0 at its elevation
    (the antenna / receiver datasheet: ``cn0_zenith_dbhz``, ``cn0_low_loss_db``): the median
    loss ``L`` gives the jammer's J/S (relative to a 45 dB-Hz signal) by inverting the
    broadband-jammer loss of :mod:`oins.sensors.gnss.signal`, ``J/N0 = Q Rc (10^(L/10) - 1)``.
    An alarm when ``L >= jamming_cn0_loss_db``, or when fewer than 4 satellites stay tracked
    of those in view; cleared when neither holds.

Protection levels (per epoch, after the update)
    Fault-free hypothesis: ``HPL0 = K_H sigma_major`` (``sigma_major`` the major semi-axis of the
    horizontal position covariance; ``K_H = sqrt(-2 ln IR)``, the Rayleigh tail bound of a 2-D
    Gaussian whose both axes are ``sigma_major``), ``VPL0 = K_V sigma_up``,
    ``K_V = Phi^-1(1 - IR / 2)``, ``IR`` = ``integrity_risk`` per epoch. Single-satellite fault
    hypotheses (satellites without wave states): a bias just below the gate's minimal detectable
    bias ``MDB_i = (k_gate + K_md) / sqrt((S^-1)_ii)`` (``k_gate`` the gate's normalized-innovation
    threshold, ``K_md = Phi^-1(1 - P_md)``) moves the snapshot solution by ``slope_i MDB_i``
    (``slope_i`` = horizontal / vertical norm of column ``i`` of ``(G^T W G)^-1 G^T W``, ``W``
    the pseudorange weights): ``HPL_i = slope_H,i MDB_i + K_md sigma_major``,
    ``VPL_i = slope_V,i MDB_i + K_md sigma_up``. ``HPL = max(HPL0, max_i HPL_i)``, the same for
    VPL. Common-mode (spoofing) faults are outside these hypotheses: they are the spoofing test's.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy import stats

from oins.fusion import error_model as em
from oins.fusion.measurements import ICB, ICD, IISB, PseudorangeModel, RangeRateModel

#: Error-state columns of the common-mode fit: position (E, N, U), velocity, clock bias, drift, GLONASS bias.
COMMON_IDX = np.array([em.IE, em.IN, em.IH, em.IVE, em.IVN, em.IVU, ICB, ICD, IISB])
SYSTEM_LETTER = {1: "G", 2: "R"}


def satellite_label(system_id: int, prn: int) -> str:
    """``"G05"`` / ``"R12"`` of a receiver column."""
    return f"{SYSTEM_LETTER.get(int(system_id), '?')}{int(prn):02d}"


def protection_factors(integrity_risk: float, p_md: float) -> tuple[float, float, float]:
    """(K_H, K_V, K_md): horizontal (Rayleigh bound on the major axis), vertical (two-sided
    Gaussian) fault-free factors for ``integrity_risk`` per epoch, missed-detection factor."""
    return (math.sqrt(-2.0 * math.log(integrity_risk)), float(stats.norm.isf(integrity_risk / 2.0)),
            float(stats.norm.isf(p_md)))


def jamming_js_from_loss_db(loss_db, chip_rate_hz):
    """J/S (dB, relative to a 45 dB-Hz signal) of a broadband jammer causing a C/N0 loss of ``loss_db``
    (inverse of :func:`oins.sensors.gnss.signal.jamming_loss_db`); -inf for no loss."""
    from oins.sensors.gnss import signal

    lin = np.maximum(10.0 ** (np.asarray(loss_db, float) / 10.0) - 1.0, 0.0)
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(signal.Q_JAM * np.asarray(chip_rate_hz, float) * lin) - signal.CN0_REF_DBHZ


def common_mode_test(y, S, G, k_snoop: float, min_rows: int):
    """Common-mode fit of innovations ``y`` (m,) of covariance ``S`` (m, m) on ``G`` (m, q).

    Returns ``(theta (q,), C (q, q), kept (m,) bool, gain (q, kept rows))``: the WLS estimate and
    its covariance under H0, after removing, one at a time, the rows whose standardized post-fit
    residual exceeds ``k_snoop`` (while more than ``min_rows`` remain); ``theta = gain @ y[kept]``.
    """
    keep = np.ones(len(y), bool)
    while True:
        idx = np.flatnonzero(keep)
        Si = np.linalg.inv(S[np.ix_(idx, idx)])
        Gk = G[idx]
        C = np.linalg.inv(Gk.T @ Si @ Gk)
        gain = C @ Gk.T @ Si
        theta = gain @ y[idx]
        r = y[idx] - Gk @ theta
        var = np.diag(S[np.ix_(idx, idx)] - Gk @ C @ Gk.T)
        w = np.abs(r) / np.sqrt(np.maximum(var, 1e-12))
        j = int(np.argmax(w))
        if w[j] <= k_snoop or len(idx) <= min_rows:
            return theta, C, keep, gain
        keep[idx[j]] = False


class GnssIntegrityMonitor:
    """The monitor of one filter run (see the module docstring).

    Parameters
    ----------
    cfg : FilterConfig (its integrity keys and the receiver's datasheet C/N0)
    meas : GnssMeasurements (receiver outputs: system, prn, C/N0, elevations, tracking, visibility)
    log : IntegrityLog the events go to
    gate_threshold : the filter gate's normalized-innovation threshold ``k_gate``
    """

    def __init__(self, cfg, meas, log, gate_threshold: float):
        self.cfg = cfg
        self.meas = meas
        self.log = log
        self.k_gate = float(gate_threshold)
        dt = float(np.median(np.diff(meas.t_s))) if len(meas.t_s) > 1 else 1.0
        self.n_wave = max(2, int(round(cfg.wave_window_s / dt)))
        self.n_spoof = max(1, int(round(cfg.spoofing_window_s / dt)))
        self.n_readmit = max(1, int(round(cfg.spoofing_readmit_s / dt)))
        self.wave_thr = float(stats.chi2.isf(cfg.wave_false_alarm, 1))
        self.spoof_thr = float(stats.chi2.isf(cfg.spoofing_false_alarm / 2.0, 6))
        self.K_H, self.K_V, self.K_md = protection_factors(cfg.integrity_risk, cfg.missed_detection_probability)
        S = len(meas.prn)
        self.nu = [deque(maxlen=self.n_wave) for _ in range(S)]  # per column: (nu_pr, nu_rate) per epoch
        self.calm = np.zeros(cfg.max_wave_satellites, int)  # epochs a slot has looked recovered
        self.jumps = np.zeros(cfg.max_wave_satellites, int)  # epochs running a slot's pseudorange was rejected
        self.n_jump = 3
        self.theta_hist: deque = deque(maxlen=self.n_spoof)
        self.spoof_hold_until = -np.inf  #: no spoofing alarm before this time (s): see hold_spoofing
        self._t_screen = None  # the last epoch screened with GNSS rows
        self._dt = dt
        self.excluded = False
        self.consistent = 0
        self.jammed = False
        self.last = {}  # the epoch's screen: per GNSS model, normalized innovations
        self.stats = {"spoofing_T1": [], "spoofing_TW": []}

    def hold_spoofing(self, until_s: float) -> None:
        """After the filter's covariance was re-opened to re-admit GNSS (oins.fusion.reacquisition):
        the spoofing history, gathered against the diverged state, is dropped, and no spoofing
        alarm is raised before ``until_s`` while the filter settles on the satellites it trusted."""
        self.theta_hist.clear()
        self.spoof_hold_until = float(until_s)

    def label(self, col: int) -> str:
        return satellite_label(self.meas.system[col], self.meas.prn[col])

    # -- jamming ----------------------------------------------------------------------------
    def jamming(self, k: int, t_s: float) -> None:
        """Jamming test of epoch ``k`` from the receiver's C/N0 and tracking states."""
        from oins.sensors.gnss import signal
        from oins.sensors.gnss.receiver import FLAG_AIRFRAME_MASKED, SYSTEM_ID

        m = self.meas
        cfg = self.cfg
        trk = m.tracked[k]
        in_view = m.visible[k] & ((m.flags[k] & FLAG_AIRFRAME_MASKED) == 0)
        n_view, n_trk = int(in_view.sum()), int(trk.sum())
        js = float("nan")
        loss = float("nan")
        if n_trk:
            cols = np.flatnonzero(trk)
            nominal = signal.cn0_dbhz(m.el_rad[k, cols], cfg.cn0_zenith_dbhz, cfg.cn0_low_loss_db)
            d = nominal - m.cn0_dbhz[k, cols]
            glo = m.system[cols] == SYSTEM_ID["GLONASS"]
            chip = np.where(glo, signal.CHIP_RATE_GLO_HZ, signal.CHIP_RATE_GPS_HZ)
            loss = float(np.median(d))
            js = float(np.median(jamming_js_from_loss_db(np.maximum(d, 0.0), chip)))
        lost = n_view >= 4 and n_trk < 4
        thr = float(jamming_js_from_loss_db(cfg.jamming_cn0_loss_db, signal.CHIP_RATE_GPS_HZ))
        on = lost or (np.isfinite(loss) and loss >= cfg.jamming_cn0_loss_db)
        if on and not self.jammed:
            self.log.add(t_s, "jamming", "gnss", js, thr, "coast" if lost else "report")
        elif self.jammed and not on:
            self.log.add(t_s, "recovered", "gnss", js, thr, "report")
        self.jammed = on

    # -- before the update: spoofing screen and the innovations of every GNSS row -------------
    def screen(self, filt, models, sats, k: int, t_s: float):
        """Test the rows of GNSS epoch ``k`` (at ``t_s``); returns the models to update with (GNSS rows removed
        while spoofing is suspected). Keeps each row's normalized innovation for :meth:`after_update`."""
        gn = [i for i, m in enumerate(models) if isinstance(m, (PseudorangeModel, RangeRateModel))]
        self.last = {}
        if not gn:
            return models
        act = filt._act()
        blocks = [models[i](filt.nominal) for i in gn]
        y = np.concatenate([b[0] for b in blocks])
        H = np.vstack([b[1] for b in blocks])
        R = np.concatenate([np.diag(getattr(models[i], "R_gate", b[2])) for i, b in zip(gn, blocks)])
        Ha = H[:, act]
        S = Ha @ filt.P[np.ix_(act, act)] @ Ha.T + np.diag(R)
        S = 0.5 * (S + S.T)
        Sinv = np.linalg.inv(S)
        d = np.diag(Sinv)
        nu = (Sinv @ y) / np.sqrt(d)  # Baarda's w: N(0, 1) per row under H0, the common parts explained by S
        o = 0
        for i, b in zip(gn, blocks):
            n = len(b[0])
            # per row: normalized innovation, and 1 / (S^-1)_ii (the variance a single-row bias is seen against)
            self.last[i] = (models[i].kind, np.asarray(sats[i]), nu[o:o + n], 1.0 / d[o:o + n])
            o += n
        if self._t_screen is not None and t_s - self._t_screen > 2.5 * self._dt:
            self.theta_hist.clear()  # a GNSS gap: the window's mean must not mix epochs across it
        self._t_screen = t_s
        G = H[:, COMMON_IDX]
        ok_cols = np.any(G != 0.0, axis=0)
        if int(ok_cols.sum()) < 7 or len(y) < int(ok_cols.sum()) + 2:
            return [m for i, m in enumerate(models) if i not in gn] if self.excluded else models
        theta, C, kept, gain = common_mode_test(y, S, G[:, ok_cols], self.k_gate, int(ok_cols.sum()) + 2)
        pv = np.flatnonzero(ok_cols)[:6] if ok_cols[:6].all() else None
        if pv is None:
            return [m for i, m in enumerate(models) if i not in gn] if self.excluded else models
        th, Cp = theta[:6], C[:6, :6]
        T1 = float(th @ np.linalg.solve(Cp, th))
        self.theta_hist.append((th, Cp, t_s) + self._multipath_rows(models, gn, blocks, sats, kept, gain, k))
        n = len(self.theta_hist)
        mean = sum(h[0] for h in self.theta_hist) / n
        TW = float(mean @ np.linalg.solve(self._window_cov(), mean))
        self.stats["spoofing_T1"].append(T1)
        self.stats["spoofing_TW"].append(TW)
        alarm = max(T1, TW) > self.spoof_thr and t_s >= self.spoof_hold_until
        if not self.excluded and alarm:
            self.excluded = True
            self.consistent = 0
            self.theta_hist.clear()
            self.log.add(t_s, "spoofing", "gnss", max(T1, TW), self.spoof_thr, "exclude_gnss")
        elif self.excluded:
            self.consistent = 0 if alarm else self.consistent + 1
            if self.consistent >= self.n_readmit:
                self.excluded = False
                self.log.add(t_s, "recovered", "gnss", max(T1, TW), self.spoof_thr, "readmit")
        if self.excluded:
            self.last = {}
            return [m for i, m in enumerate(models) if i not in gn]
        return models

    def _multipath_rows(self, models, gn, blocks, sats, kept, gain, k: int):
        """(A (6, p), satellite columns (p,), multipath sigmas (p,) m) of epoch ``k``'s kept
        pseudorange rows: the common-mode fit's gain on them (position and velocity) and the
        filter's assumed multipath (``multipath_zenith_m``, ``multipath_low_m``) at their elevation."""
        from oins.sensors.gnss import multipath

        kinds = np.concatenate([np.full(len(b[0]), isinstance(models[i], PseudorangeModel)) for i, b in zip(gn, blocks)])
        cols = np.concatenate([np.asarray(sats[i], int) for i in gn])
        idx = np.flatnonzero(kept)
        A = gain[:6]
        pr = kinds[idx]
        el = np.maximum(self.meas.el_rad[k, cols[idx][pr]], math.radians(1.0))
        sig = multipath.sigma_m(el, self.cfg.multipath_zenith_m, self.cfg.multipath_low_m)
        return A[:, pr], cols[idx][pr], np.asarray(sig, float)

    def _window_cov(self) -> np.ndarray:
        """(6, 6) covariance of the window's mean fit: the epochs' own ``C_k`` plus the multipath
        they share across epochs (module docstring)."""
        h = list(self.theta_hist)
        n = len(h)
        out = sum(x[1] for x in h)
        tau = self.cfg.multipath_tau_s
        for j in range(n):
            for k in range(j + 1, n):
                Aj, cj, sj = h[j][3:]
                Ak, ck, sk = h[k][3:]
                same = cj[:, None] == ck[None, :]
                if not same.any():
                    continue
                D = np.where(same, math.exp(-abs(h[k][2] - h[j][2]) / tau) * np.outer(sj, sk), 0.0)
                X = Aj @ D @ Ak.T
                out = out + X + X.T
        return out / n**2

    # -- after the update: wave-structure errors ----------------------------------------------
    def after_update(self, filt, models, info, t_s: float, tracked_cols, reset_sigma) -> None:
        """Feed the innovations of the rows used to the wave test; start / stop wave slots.

        ``tracked_cols``: satellite columns with pseudoranges this epoch; ``reset_sigma(col)``:
        the Gauss-Markov prior sigma of a satellite (m) when its slot is released."""
        nom = filt.nominal
        cfg = self.cfg
        rejected = {(kind, i) for kind, i, _ in info.rejected} if info is not None else set()
        per_col: dict[int, list] = {}
        for _, (kind, cols, nu, _) in self.last.items():
            j = 0 if kind == "pr" else 1
            for r, (c, v) in enumerate(zip(cols.tolist(), nu.tolist())):
                if (kind, r) in rejected:
                    continue
                per_col.setdefault(c, [np.nan, np.nan])[j] = v
        tracked = set(np.asarray(tracked_cols, int).tolist())
        # pseudorange rows of satellites with wave states rejected by the gate: a jump of their error
        slot_of = {int(c): w for w, c in enumerate(nom.wave_sat.tolist()) if c >= 0} if nom.wave_sat is not None else {}
        jumped = {}
        for i, (kind, cols, _, _) in self.last.items():
            if kind == "pr":
                for r, c in enumerate(cols.tolist()):
                    if c in slot_of and ("pr", r) in rejected:
                        jumped[c] = next(abs(w) for k, rr, w in info.rejected if (k, rr) == ("pr", r))
        for c, w in slot_of.items():
            self.jumps[w] = self.jumps[w] + 1 if c in jumped else 0
            if self.jumps[w] >= self.n_jump:  # the error changed its law: restart the slot
                filt.restart_wave(w, self._restart_sigmas(filt, w))
                self.jumps[w] = 0
                self.calm[w] = 0
                self.nu[c].clear()
                self.log.add(t_s, "wave_error", "gnss", jumped[c], self.k_gate, "reset_states", self.label(c))
        # slots of satellites no longer tracked are released
        if nom.wave_sat is not None:
            for w, c in enumerate(nom.wave_sat.tolist()):
                if c >= 0 and c not in tracked:
                    filt.stop_wave(w)
                    self.log.add(t_s, "recovered", "gnss", float("nan"), float("nan"), "remove_states", self.label(c))
        for c in range(len(self.nu)):
            if c in per_col:
                self.nu[c].append(tuple(per_col[c]))
            elif c not in tracked:
                self.nu[c].clear()
        if nom.wave_m is None:
            return
        in_slot = {int(c): w for w, c in enumerate(nom.wave_sat.tolist()) if c >= 0}
        for c in sorted(per_col):
            if len(self.nu[c]) < self.n_wave:
                continue
            T = self.sequence_statistic(c)
            if T <= self.wave_thr:
                continue
            self.nu[c].clear()
            if c in in_slot:  # the error changed its law (seed: switching at unknown times): restart the slot
                w = in_slot[c]
                filt.restart_wave(w, self._restart_sigmas(filt, w))
                self.calm[w] = 0
                self.log.add(t_s, "wave_error", "gnss", T, self.wave_thr, "reset_states", self.label(c))
                continue
            free = np.flatnonzero(nom.wave_sat < 0)
            if free.size and len(in_slot) + 1 <= len(tracked) - 4:
                w = int(free[0])
                filt.start_wave(w, c, (cfg.wave_sigma_m, cfg.wave_rate_sigma_mps, cfg.wave_accel_sigma_mps2))
                self.calm[w] = 0
                in_slot[c] = w
                self.log.add(t_s, "wave_error", "gnss", T, self.wave_thr, "add_states", self.label(c))
            else:
                self.log.add(t_s, "wave_error", "gnss", T, self.wave_thr, "report", self.label(c))
        # recovery: rate and acceleration consistent with zero, rate known well enough
        for w, c in enumerate(nom.wave_sat.tolist()):
            if c < 0:
                continue
            cols = nom.wave_cols(w)
            x = nom.wave_m[w, 1:]
            P = filt.P[np.ix_(cols[1:], cols[1:])]
            q = float(x @ np.linalg.solve(P, x))
            calm = q <= self.wave_thr and math.sqrt(P[0, 0]) <= cfg.wave_recovered_rate_mps
            self.calm[w] = self.calm[w] + 1 if calm else 0
            if self.calm[w] >= self.n_wave:
                e, se = float(nom.wave_m[w, 0]), math.sqrt(filt.P[cols[0], cols[0]])
                filt.stop_wave(w)
                filt.reset_satellite(c, max(reset_sigma(c), abs(e) + 3.0 * se))
                self.calm[w] = 0
                self.nu[c].clear()
                self.log.add(t_s, "recovered", "gnss", q, self.wave_thr, "remove_states", self.label(c))

    def sequence_statistic(self, c: int) -> float:
        """Windowed test statistic of satellite column ``c``: ``(sum w_rate / sqrt(n))^2`` over the
        window, chi-square with 1 dof under H0 (the rate rows' tracking noise is white)."""
        a = np.array(self.nu[c], float)
        v = a[np.isfinite(a[:, 1]), 1]
        if len(v) < self.n_wave // 2:
            return 0.0
        z = float(v.sum() / math.sqrt(len(v)))
        u = a[np.isfinite(a[:, 0]), 0]  # the pseudorange rows' sum, kept as a diagnostic only
        self.stats.setdefault("wave_T", []).append((c, z * z, float(u.sum() / math.sqrt(len(u))) if len(u) else 0.0, z))
        return z * z

    def _restart_sigmas(self, filt, w: int):
        """Sigmas of a restarted slot: the configured priors, the error's widened to cover zero and its estimate."""
        cfg = self.cfg
        nom = filt.nominal
        e = float(nom.wave_m[w, 0])
        se = math.sqrt(filt.P[nom.wave_cols(w)[0], nom.wave_cols(w)[0]])
        return (max(cfg.wave_sigma_m, abs(e) + 3.0 * se), cfg.wave_rate_sigma_mps, cfg.wave_accel_sigma_mps2)

    # -- protection levels -------------------------------------------------------------------
    def protection_levels(self, filt, models) -> tuple[float, float]:
        """(HPL, VPL) m of the filter's solution after the epoch's update (module docstring)."""
        Pp = filt.P[np.ix_([em.IE, em.IN, em.IH], [em.IE, em.IN, em.IH])]
        s_major = math.sqrt(max(float(np.linalg.eigvalsh(Pp[:2, :2])[-1]), 0.0))
        s_up = math.sqrt(max(float(Pp[2, 2]), 0.0))
        hpl, vpl = self.K_H * s_major, self.K_V * s_up
        pr = [(i, m) for i, m in enumerate(models) if isinstance(m, PseudorangeModel)]
        if not pr or self.excluded:
            return hpl, vpl
        i, m = pr[0]
        entry = self.last.get(i)
        _, H, _ = m(filt.nominal)
        G = H[:, [em.IE, em.IN, em.IH, ICB, IISB]]
        G = G[:, np.any(G != 0.0, axis=0)]
        if entry is None or len(m.z) <= G.shape[1]:
            return hpl, vpl
        Wd = 1.0 / np.diag(m.R_gate if hasattr(m, "R_gate") else m.R)
        A = np.linalg.solve(G.T @ (G * Wd[:, None]), (G * Wd[:, None]).T)  # (q, m)
        mdb = (self.k_gate + self.K_md) * np.sqrt(entry[3])
        free = filt.nominal.wave_slot_of(m.sat_cols) < 0
        sl_h = np.hypot(A[0], A[1]) * mdb
        sl_v = np.abs(A[2]) * mdb
        if free.any():
            hpl = max(hpl, float(np.max(sl_h[free])) + self.K_md * s_major)
            vpl = max(vpl, float(np.max(sl_v[free])) + self.K_md * s_up)
        return hpl, vpl


__all__ = ["GnssIntegrityMonitor", "common_mode_test", "protection_factors", "jamming_js_from_loss_db",
           "satellite_label", "COMMON_IDX"]
