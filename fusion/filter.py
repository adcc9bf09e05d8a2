"""Tightly coupled, closed-loop error-state Kalman filter (seed section 3.1-3.2).

The strapdown mechanization (:class:`oins.fusion.strapdown.Strapdown`, free vertical
channel) integrates the IMU increments, corrected by the filter's current sensor-error
estimates. The error state (27 + one per satellite in use, :mod:`oins.fusion.measurements`: the 21 INS errors of
:mod:`oins.fusion.error_model`, receiver clock bias and drift, GLONASS-minus-GPS bias, baro
bias, common iono / tropo model errors; all *computed minus true*, sensor states = the
errors left in the corrected increments) is propagated at its own rate (``propagation_step_s``) with ``Phi`` and ``Qd``
of :func:`oins.fusion.discretize.discretize` (series of seed eq 38), the model rebuilt
each step from the navigation solution and the mean rates of the step.

At every GNSS epoch the measurement vector is the INS-predicted minus measured
pseudoranges and pseudorange rates of all tracked satellites (receiver corrections applied
as the receiver does) and the baro height; rows are tested before use (see
:meth:`ErrorStateFilter.update`): the whole innovation vector against ``chi2(m)`` and,
while it fails, the row with the largest normalized innovation (``w_i = (S^-1 y)_i /
sqrt((S^-1)_ii)``, Baarda's data snooping on the innovations) is excluded -- the seed's
exclusion of bad pseudoranges by their INS-predicted values. The update is Joseph's form;
``P`` is symmetrized and checked positive semi-definite after every step. Feedback: the
estimate corrects the navigation state, the clock/baro states and the sensor-error
estimates, and the error state is reset to zero.

IMU misalignment (``cfg.imu_misalignment_states``, default): 6 random-constant states (block
``misalign`` of :mod:`oins.fusion.measurements`), the small angles of the gyro and accelerometer
triads against the body axes, prior the grade's datasheet sigma; they drive the attitude and
velocity errors (:func:`oins.fusion.error_model.misalignment_columns`) and their estimates
correct the increments. Without them the misalignment is folded into the scale-factor sigmas,
which a turn shows to be wrong: the attitude turns optimistic after it (README, Filter).

Pseudorange errors: the common iono / tropo model errors are states; with
``satellite_bias_states`` (default) so is the slow part of each tracked satellite's error
(signal in space, per-satellite iono / tropo residuals; one Gauss-Markov state per
satellite, started at acquisition, dropped at loss of lock, only the states in use enter
the products). The rows keep code noise and multipath (:func:`pseudorange_split`), times
``pr_sigma_scale``. Treated as white, the slow errors are averaged down epoch after epoch
and the filter turns optimistic (mean NEES 19 instead of 11 over the first 10 min of
seed-male).

Camera (pixel) rows would be added as one more model in :func:`epoch_models`
(see the :mod:`oins.fusion.measurements` docstring); not implemented yet.

Integrity (``cfg.integrity``): at every GNSS epoch :class:`oins.fusion.gnss_integrity.GnssIntegrityMonitor`
tests the C/N0 for jamming, screens the GNSS rows for a coherent counterfeit before the update
(all of them left out while it is suspected), feeds the innovations of the rows used to the
wave-error test after it (starting / stopping the satellites' ``wave`` states) and gives the
protection levels; its events are the run's :class:`~oins.fusion.integrity_events.IntegrityLog`
(:attr:`FilterResult.integrity`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import linalg, stats

from oins import earth
from oins.errors import ValidationError
from oins.fusion import error_model as em
from oins.fusion.discretize import discretize
from oins.fusion.integrity_events import IntegrityLog
from oins.fusion.map_field import FREE
from oins.fusion.measurements import (ICB, ICD, IBARO, IIONO, IISB, ITROPO, N_X, BaroHeightModel, Nominal, PseudorangeModel,
                                      RangeRateModel, apply_error)
from oins.fusion.strapdown import NavSolution, NavState, Strapdown, segment_carry
from oins.rotations import rotvec_from_dcm

log = logging.getLogger(__name__)

#: State indices of the 9-dof NEES: position (E, N, U), velocity (E, N, U), attitude.
NEES_IDX = np.array([em.IE, em.IN, em.IH, em.IVE, em.IVN, em.IVU, 4, 5, 6])


@dataclass
class Rejection:
    """One measurement row excluded by the gate."""

    t_s: float
    kind: str  #: "pr", "rate" or "baro"
    sat: int  #: satellite column of the GnssMeasurements (-1 for baro)
    w: float  #: normalized innovation of the row when it was excluded


@dataclass
class UpdateInfo:
    used: dict = field(default_factory=dict)  #: kind -> rows used
    rejected: list = field(default_factory=list)  #: (kind, index within kind, w)
    test_statistic: float = 0.0  #: y^T S^-1 y of the rows used
    dof: int = 0


def _block_diag(blocks: list) -> np.ndarray:
    """Block-diagonal matrix of square ``blocks`` (one block is returned as it is)."""
    return np.asarray(blocks[0], float) if len(blocks) == 1 else linalg.block_diag(*blocks)


def check_covariance(P, where: str = "") -> np.ndarray:
    """Symmetrize ``P`` and raise :class:`ValidationError` unless it is finite and positive semi-definite.

    A Cholesky factorization of the diagonally scaled matrix plus 1e-9 I proves that its
    smallest eigenvalue is above -1e-9 (relative); only when it fails are the eigenvalues
    computed (to report or to accept a matrix that is PSD within that tolerance).
    """
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        raise ValidationError("P", "finite", "non-finite entries", where)
    scale = max(float(np.max(np.diag(P))), 1e-300)
    A = P / scale
    try:
        np.linalg.cholesky(A + 1e-9 * np.eye(len(A)))
        return P
    except np.linalg.LinAlgError:
        pass
    lo = float(np.linalg.eigvalsh(A)[0])
    if lo < -1e-9:
        raise ValidationError("P", "positive semi-definite", f"min eigenvalue {lo * scale:.3e}", where)
    return P


class ErrorStateFilter:
    """The filter: owner of the covariance ``P`` (N_X, N_X), the nominal state and the sensor estimates.

    Parameters
    ----------
    nominal : Nominal at the start
    P0 : (N_X, N_X)
    imu_psd : (12, 12) noise PSD of :func:`oins.fusion.error_model.noise_psd`
    clock_psd : (S_b m^2/s, S_d m^2/s^3) of the receiver oscillator
    isb_psd, baro_psd : random-walk PSDs of the GLONASS bias and the baro bias, m^2/s
    gate_probability : false-alarm probability of each innovation test
    atmo_gm : ((sigma, tau_s) iono, (sigma, tau_s) tropo) Gauss-Markov models of the common
        relative model errors
    sat_bias_tau_s : correlation time of the per-satellite pseudorange-error states (when the
        nominal has them; their sigmas are :attr:`sat_sigma_m`, set per epoch)
    """

    def __init__(self, nominal: Nominal, P0, imu_psd, clock_psd, isb_psd: float, baro_psd: float,
                 gate_probability: float = 1e-3, atmo_gm=((0.0, 1800.0), (0.0, 3600.0)), sat_bias_tau_s: float = 600.0):
        self.nominal = nominal
        self.n = nominal.n_states
        self.P = check_covariance(np.array(P0, float), "P0")
        if self.P.shape != (self.n, self.n):
            raise ValidationError("P0", f"shape ({self.n}, {self.n})", self.P.shape)
        self.sat_bias_tau_s = sat_bias_tau_s
        self.sat_sigma_m = np.zeros(nominal.n_sat)
        #: (sigma m, tau s) of the signal-in-space states (block ``sis``, when the nominal has it)
        self.sis_gm = (0.6, 7200.0)
        #: states in use: the core and calibration always; satellites and landmark slots when
        #: started. The others are decoupled (zero rows of P) and left out of the products.
        self.active = np.zeros(self.n, bool)
        self.active[:N_X] = True
        self.active[nominal.block("calib")] = True
        self.active[nominal.block("radalt")] = True
        self.active[nominal.block("misalign")] = True
        #: random-walk PSD of the calibration states (6,), per second
        self.calib_psd = np.zeros(nominal.n_calib)
        #: (sigma m, tau) of the radar-altimeter range-error state: tau in s, or a function of the
        #: ground speed (m/s) giving it (a correlation length over the speed: radalt_model.py)
        self.radalt_gm = (10.0, 120.0)
        #: PSD of the white noise driving the wave-error accelerations, (m/s^2)^2 / s
        self.wave_accel_psd = 1e-10
        self.Q = np.asarray(imu_psd, float)
        self.clock_psd = clock_psd
        self.isb_psd = isb_psd
        self.baro_psd = baro_psd
        self.p_gate = gate_probability
        self.atmo_gm = atmo_gm
        self.w_threshold = float(stats.norm.ppf(1.0 - gate_probability / 2.0))
        # sensor-error estimates applied to the increments: gyro bias, gyro scale, accel bias, accel scale
        self.bg = np.zeros(3)
        self.kg = np.zeros(3)
        self.ba = np.zeros(3)
        self.ka = np.zeros(3)
        # IMU misalignment estimates (rad), gyro and accelerometer triads (with the ``misalign`` block)
        self.mg = np.zeros(3)
        self.ma = np.zeros(3)
        self.t_s = 0.0

    # -- propagation ---------------------------------------------------------------------
    def correct_increments(self, dt_s, dtheta_rad, dv_mps):
        """Increments (K, 3) with the current sensor-error estimates removed (``dt_s`` (K,)): bias,
        scale factor, then (with the ``misalign`` block) the misalignment, ``x <- (I + [m x])^-1 x``
        (the inverse of the sensor model of :mod:`oins.sensors.imu`)."""
        dt = np.asarray(dt_s, float)[:, None]
        dth = (dtheta_rad - self.bg * dt) / (1.0 + self.kg)
        dv = (dv_mps - self.ba * dt) / (1.0 + self.ka)
        if self.nominal.n_misalign:
            dth = dth @ np.linalg.inv(np.eye(3) + em.skew(self.mg)).T
            dv = dv @ np.linalg.inv(np.eye(3) + em.skew(self.ma)).T
        return dth, dv

    def _act(self) -> np.ndarray:
        """State indices in use (core, calibration, started satellites and landmark slots)."""
        return np.flatnonzero(self.active)

    def _dynamic(self) -> np.ndarray:
        """Indices in use that evolve in time or drive the INS errors (core, satellites, wave, radar
        altimeter, IMU misalignment); map nodes, calibration and landmarks are constants."""
        act = self._act()
        return act[act < self.nominal.block("map").start]

    def _tau_s(self, tau) -> float:
        if callable(tau):
            v = np.asarray(self.nominal.nav.v_n_mps, float)
            return float(tau(math.hypot(v[0], v[1])))
        return float(tau)

    def radalt_tau_s(self) -> float:
        """The radar-altimeter error state's correlation time now, s (see :attr:`radalt_gm`)."""
        return self._tau_s(self.radalt_gm[1])

    def propagate(self, nav: NavState, f_ib_b_mps2, omega_ib_b_radps, T: float) -> None:
        """Propagate ``P`` over ``T`` with the model at ``nav`` (the step's start) and the step's mean rates.

        Only the dynamic block (core and satellite states) has a transition matrix; the
        constant blocks (calibration, landmarks) keep their covariance and their
        cross-covariance is carried by ``Phi``: ``P_ds <- Phi P_ds``.
        """
        ell = self.nominal.ellipsoid
        C = nav.C_nb
        dyn = self._dynamic()
        n = len(dyn)
        F = np.zeros((n, n))
        F[:21, :21] = em.system_matrix(nav.lat_rad, nav.h_m, nav.v_n_mps, C, f_ib_b_mps2, omega_ib_b_radps, ell,
                                       vertical="free")
        F[ICB, ICD] = 1.0
        GQG = np.zeros((n, n))
        G = em.noise_matrix(C, "free")
        GQG[:21, :21] = G @ self.Q @ G.T
        GQG[ICB, ICB], GQG[ICD, ICD] = self.clock_psd
        GQG[IISB, IISB] = self.isb_psd
        GQG[IBARO, IBARO] = self.baro_psd
        for i, (sig, tau) in zip((IIONO, ITROPO), self.atmo_gm):
            F[i, i] = -1.0 / tau
            GQG[i, i] = 2.0 * sig**2 / tau
        sat = np.flatnonzero((dyn >= N_X) & (dyn < self.nominal.block("sat").stop))
        if sat.size:
            F[sat, sat] = -1.0 / self.sat_bias_tau_s
            GQG[sat, sat] = 2.0 * self.sat_sigma_m[dyn[sat] - N_X] ** 2 / self.sat_bias_tau_s
        sb = self.nominal.block("sis")
        ss = np.flatnonzero((dyn >= sb.start) & (dyn < sb.stop))
        if ss.size:
            F[ss, ss] = -1.0 / self.sis_gm[1]
            GQG[ss, ss] = 2.0 * self.sis_gm[0] ** 2 / self.sis_gm[1]
        wb = self.nominal.block("wave")
        wv = np.flatnonzero((dyn >= wb.start) & (dyn < wb.stop))
        if wv.size:  # (e, e', e''): e' = e', e'' ' = white noise of PSD wave_accel_psd
            kind = (dyn[wv] - wb.start) % 3
            F[wv[kind < 2], wv[kind < 2] + 1] = 1.0
            GQG[wv[kind == 2], wv[kind == 2]] = self.wave_accel_psd
        i = np.flatnonzero(dyn == self.nominal.block("radalt").start) if self.nominal.n_radalt else []
        if len(i):
            tau = self.radalt_tau_s()
            F[i, i] = -1.0 / tau
            GQG[i, i] = 2.0 * self.radalt_gm[0] ** 2 / tau
        if self.nominal.n_misalign:  # random constants driving the attitude and velocity errors
            mb = self.nominal.block("misalign")
            mis = np.flatnonzero((dyn >= mb.start) & (dyn < mb.stop))
            F[np.ix_(np.arange(4, 7), mis[:3])] = em.misalignment_columns(C, omega_ib_b_radps, "gyro")
            F[np.ix_(em.IV3, mis[3:])] = em.misalignment_columns(C, f_ib_b_mps2, "accel")
        Phi, Qd = discretize(F, GQG, T, "series")
        act = self._act()
        static = act[~np.isin(act, dyn)]
        dd = np.ix_(dyn, dyn)
        self.P[dd] = Phi @ self.P[dd] @ Phi.T + Qd
        if static.size:
            ds = np.ix_(dyn, static)
            self.P[ds] = Phi @ self.P[ds]
            self.P[np.ix_(static, dyn)] = self.P[ds].T
            cal = np.arange(self.n)[self.nominal.block("calib")]
            if cal.size:
                self.P[cal, cal] += self.calib_psd * T
        ix = np.ix_(act, act)
        self.P[ix] = check_covariance(self.P[ix], f"propagation to t = {self.t_s + T:.3f} s")
        self.t_s += T

    # -- update --------------------------------------------------------------------------
    def _release(self, i) -> None:
        """Take state(s) ``i`` out of use: their rows and columns of P zeroed (marginalized)."""
        self.P[i, :] = 0.0
        self.P[:, i] = 0.0
        self.active[i] = False

    def _start(self, i: int, var: float) -> None:
        """Put state ``i`` in use with variance ``var``, independent of every other state."""
        self._release(i)
        self.P[i, i] = var
        self.active[i] = True
        self.nominal._cache.clear()

    def reset_satellite(self, col: int, sigma_m: float) -> None:
        """(Re)start the pseudorange-error state of satellite column ``col``: zero estimate, prior ``sigma_m``."""
        self.nominal.sat_bias_m[col] = 0.0
        self._start(N_X + int(col), sigma_m**2)
        self.sat_sigma_m[col] = sigma_m

    def drop_satellite(self, col: int) -> None:
        """Stop the state of a satellite no longer tracked (restarted by :meth:`reset_satellite`)."""
        self._release(N_X + int(col))

    def start_sis(self, col: int) -> None:
        """(Re)start the signal-in-space state of satellite column ``col`` (block ``sis``): zero
        estimate, prior ``sis_gm[0]``, independent of the rest."""
        self.nominal.sis_m[col] = 0.0
        self._start(self.nominal.block("sis").start + int(col), self.sis_gm[0] ** 2)

    def drop_sis(self, col: int) -> None:
        """Stop the signal-in-space state of a satellite no longer tracked."""
        self._release(self.nominal.block("sis").start + int(col))

    # -- wave-error slots (seed eq 23) --------------------------------------------------------
    def start_wave(self, slot: int, col: int, sigma) -> None:
        """Give satellite column ``col`` the wave-error states of ``slot``: the error state takes
        over the satellite's Gauss-Markov state (its estimate and its cross-covariance, plus
        ``sigma[0]**2``), the rate and acceleration start at zero with sigmas ``sigma[1:]``,
        uncorrelated; the Gauss-Markov state is stopped."""
        nom = self.nominal
        e, r, a = nom.wave_cols(slot)
        i = N_X + int(col)
        had = nom.sat_bias_m is not None and self.active[i]
        for j in (e, r, a):
            self.P[j, :] = 0.0
            self.P[:, j] = 0.0
        nom.wave_m[slot] = 0.0
        if had:
            self.P[e, :] = self.P[i, :]
            self.P[:, e] = self.P[:, i]
            self.P[e, e] = self.P[i, i]
            nom.wave_m[slot, 0] = nom.sat_bias_m[col]
            self.drop_satellite(col)
            nom.sat_bias_m[col] = 0.0
        self.P[e, e] += float(sigma[0]) ** 2
        self.P[r, r] = float(sigma[1]) ** 2
        self.P[a, a] = float(sigma[2]) ** 2
        nom.wave_sat[slot] = int(col)
        self.active[[e, r, a]] = True
        nom._cache.clear()
        ix = np.ix_(self._act(), self._act())
        self.P[ix] = check_covariance(self.P[ix], f"wave states of column {col} at t = {self.t_s:.3f} s")

    def restart_wave(self, slot: int, sigma) -> None:
        """Restart the states of ``slot`` (same satellite): estimates kept, covariance reset to
        ``diag(sigma)**2`` and decoupled from the other states."""
        cols = self.nominal.wave_cols(slot)
        self.P[cols, :] = 0.0
        self.P[:, cols] = 0.0
        self.P[cols, cols] = np.asarray(sigma, float) ** 2

    def stop_wave(self, slot: int) -> int:
        """Marginalize the wave-error states of ``slot`` out; returns the satellite column it held."""
        nom = self.nominal
        self._release(nom.wave_cols(slot))
        col = int(nom.wave_sat[slot])
        nom.wave_sat[slot] = -1
        nom.wave_m[slot] = 0.0
        nom._cache.clear()
        return col

    # -- landmarks -----------------------------------------------------------------------
    def free_landmark_slots(self) -> np.ndarray:
        """Landmark slots not in use."""
        cols = self.nominal.landmark_cols(np.arange(self.nominal.n_landmarks))
        return np.flatnonzero(~self.active[cols[:, 0]]) if len(cols) else np.zeros(0, int)

    def start_landmark(self, slot: int, X_e_m, init) -> None:
        """Start landmark ``slot`` at ECEF ``X_e_m`` (3,); ``init(P, nominal, act)`` fills its
        covariance and cross-covariance in place (e.g. :func:`oins.fusion.camera_model.initialize_landmark`)."""
        cols = self.nominal.landmark_cols([slot])[0]
        self.nominal.landmark_e_m[slot] = X_e_m
        self.nominal._cache.clear()
        self.active[cols] = True
        init(self.P, self.nominal, self._act())
        ix = np.ix_(self._act(), self._act())
        self.P[ix] = check_covariance(self.P[ix], f"landmark start at t = {self.t_s:.3f} s")

    # -- map-error nodes (oins.fusion.map_field) -----------------------------------------
    def free_map_slots(self) -> np.ndarray:
        """Map-node slots not in use."""
        return np.flatnonzero(~self.active[self.nominal.block("map")])

    def start_map_node(self, slot: int, ij, sigma_m: float) -> None:
        """Start map-node ``slot`` at lattice index ``ij`` (2,): zero estimate, prior ``sigma_m``,
        independent of every other state."""
        self.nominal.map_node[slot] = np.asarray(ij, np.int64)
        self.nominal.map_bias_m[slot] = 0.0
        self._start(self.nominal.block("map").start + int(slot), float(sigma_m) ** 2)

    def drop_map_node(self, slot: int) -> None:
        """Marginalize map-node ``slot`` out."""
        self._release(self.nominal.block("map").start + int(slot))
        self.nominal.map_node[slot] = FREE

    def drop_landmark(self, slot: int) -> None:
        """Marginalize landmark ``slot`` out (its rows and columns of P are removed from use)."""
        self._release(self.nominal.landmark_cols([slot])[0])

    def update(self, models) -> tuple[np.ndarray, UpdateInfo]:
        """Gate, then Joseph-update with the rows of ``models``; returns ``(dx (n,), info)``.

        The state correction is *not* applied here (see :meth:`feedback`).
        """
        info = UpdateInfo()
        blocks = [m(self.nominal) for m in models]
        if not blocks:
            return np.zeros(self.n), info
        act = self._act()
        y = np.concatenate([b[0] for b in blocks])
        H = np.vstack([b[1] for b in blocks])
        if np.any(H[:, ~self.active]):
            raise ValidationError("H", "zero on the states of satellites not in use", None, f"t = {self.t_s:.3f} s")
        H = H[:, act]
        R = _block_diag([b[2] for b in blocks])
        # the gate tests one epoch's innovation: the models' single-epoch covariance when they
        # de-weight their rows for time-correlated errors (R_gate), else R
        R_gate = _block_diag([getattr(m, "R_gate", b[2]) for m, b in zip(models, blocks)])
        labels = [(m.kind, i) for m in models for i in range(len(m.z))]
        keep = np.ones(len(y), bool)
        ix = np.ix_(act, act)
        P = self.P[ix]
        while keep.any():
            idx = np.flatnonzero(keep)
            Hk = H[idx]
            S = Hk @ P @ Hk.T + R_gate[np.ix_(idx, idx)]
            Sinv = np.linalg.inv(0.5 * (S + S.T))
            a = Sinv @ y[idx]
            T = float(y[idx] @ a)
            if T <= self._chi2_threshold(len(idx)):
                break
            w = a / np.sqrt(np.diag(Sinv))
            j = int(np.argmax(np.abs(w)))
            if abs(w[j]) < self.w_threshold:
                break  # no single row to blame: keep them all
            keep[idx[j]] = False
            info.rejected.append((*labels[idx[j]], float(w[j])))
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            return np.zeros(self.n), info
        Hk, yk, Rk = H[idx], y[idx], R[np.ix_(idx, idx)]
        S = Hk @ P @ Hk.T + Rk
        S = 0.5 * (S + S.T)
        Sinv = np.linalg.inv(S)
        K = P @ Hk.T @ Sinv
        dx = np.zeros(self.n)
        dx[act] = K @ yk
        A = np.eye(len(act)) - K @ Hk
        self.P[ix] = check_covariance(A @ P @ A.T + K @ Rk @ K.T, f"update at t = {self.t_s:.3f} s")
        info.test_statistic = float(yk @ Sinv @ yk)
        info.dof = int(idx.size)
        for kind, _ in (labels[i] for i in idx):
            info.used[kind] = info.used.get(kind, 0) + 1
        return dx, info

    def _chi2_threshold(self, dof: int) -> float:
        cache = self.__dict__.setdefault("_chi2_cache", {})
        if dof not in cache:
            cache[dof] = float(stats.chi2.ppf(1.0 - self.p_gate, dof))
        return cache[dof]

    def feedback(self, dx) -> None:
        """Apply the estimate ``dx`` (N_X,): correct the nominal and sensor estimates; the error state is reset."""
        self.nominal = apply_error(self.nominal, -np.asarray(dx, float))
        self.bg = self.bg + dx[em.IBG]
        self.kg = (1.0 + self.kg) * (1.0 + dx[em.IKG]) - 1.0
        self.ba = self.ba + dx[em.IBA]
        self.ka = (1.0 + self.ka) * (1.0 + dx[em.IKA]) - 1.0
        if self.nominal.n_misalign:
            d = dx[self.nominal.block("misalign")]
            self.mg = self.mg + d[:3]
            self.ma = self.ma + d[3:]


@dataclass
class FilterResult:
    """Filter output at the GNSS epochs (after the update).

    solution : NavSolution; sigma : (N, N_X) 1-sigma (the per-satellite states left out); clock : (N, 4) bias m, drift m/s, isb m,
    baro bias m; n_used : (N, 5) rows used per kind of :data:`ROW_KINDS` (pseudorange, rate, baro,
    camera, radar altimeter; aiding rows since the previous epoch); n_rejected : (N,);
    rejections : list of :class:`Rejection`; P_nees : (N, 9, 9) covariance of :data:`NEES_IDX`;
    sensor : (N, 12) gyro bias rad/s, gyro scale, accel bias m/s^2, accel scale estimates;
    calib : (N, 12) camera calibration estimates (df, dcx, dcy px, boresight rotation vector rad)
    and their 1-sigma, NaN without calibration states; protection_m : (N, 2) HPL, VPL m;
    integrity : IntegrityLog of the GNSS integrity monitor (:mod:`oins.fusion.gnss_integrity`).
    """

    solution: NavSolution
    sigma: np.ndarray
    clock: np.ndarray
    n_used: np.ndarray
    n_rejected: np.ndarray
    rejections: list
    P_nees: np.ndarray
    sensor: np.ndarray
    calib: np.ndarray | None = None
    #: (N, 2) horizontal and vertical protection levels, m (NaN without the integrity monitor)
    protection_m: np.ndarray | None = None
    integrity: IntegrityLog = field(default_factory=IntegrityLog)  #: the GNSS monitor's events
    monitor: dict = field(default_factory=dict)  #: test statistics of the monitor (diagnostics)
    #: wave slots per epoch: (satellite column (N, W) -1 free, estimates (N, W, 3) m, m/s, m/s^2, 1-sigma (N, W, 3))
    wave: tuple | None = None
    #: (N, 12) IMU misalignment estimates, gyro then accelerometer triad (rad), then their 1-sigma; None without those states
    misalign: np.ndarray | None = None


def pseudorange_split(meas, k: int, cols, cfg):
    """(white sigma (m,), slowly varying sigma (m,)) of the corrected pseudoranges of satellites
    ``cols`` at epoch ``k``, from the filter's own error model (``cfg``: FilterConfig, datasheet
    values) and the receiver's outputs (C/N0, elevation, its model delays): code noise (C/N0,
    the DLL) and multipath are the fast part; signal in space and the per-satellite parts of
    the iono / tropo model residuals the slow one (the common parts are states; with
    ``satellite_sis_states`` the signal in space is a state of its own and leaves the slow part)."""
    from oins.sensors.gnss import multipath, signal
    from oins.sensors.gnss.receiver import SYSTEM_ID

    glo = meas.system[cols] == SYSTEM_ID["GLONASS"]
    chip = np.where(glo, signal.CHIP_RATE_GLO_HZ, signal.CHIP_RATE_GPS_HZ)
    cn0 = np.maximum(meas.cn0_dbhz[k, cols], 10.0)
    code = signal.code_sigma_m(cn0, chip, cfg.dll_bandwidth_hz, cfg.correlator_spacing_chips)
    mp = multipath.sigma_m(np.maximum(meas.el_rad[k, cols], math.radians(1.0)), cfg.multipath_zenith_m,
                           cfg.multipath_low_m)
    si = cfg.iono_residual * math.sqrt(1.0 - cfg.iono_common_share)
    st = cfg.tropo_residual * math.sqrt(1.0 - cfg.tropo_common_share)
    sis2 = 0.0 if cfg.satellite_sis_states else cfg.sis_sigma_m**2
    slow2 = sis2 + (si * meas.iono_corr_m[k, cols]) ** 2 + (st * meas.tropo_corr_m[k, cols]) ** 2
    return np.sqrt(code**2 + mp**2), np.sqrt(slow2)


def common_model_sigmas(cfg) -> tuple[float, float]:
    """(iono, tropo) rms relative errors of the receiver's models common to all satellites (the filter's assumption)."""
    return cfg.iono_residual * math.sqrt(cfg.iono_common_share), cfg.tropo_residual * math.sqrt(cfg.tropo_common_share)


def epoch_models(meas, k: int, cfg, baro=None, sat_states: bool = False):
    """Measurement models of GNSS epoch ``k``: ``(models, satellite columns per model)``.

    With ``sat_states`` the pseudorange rows carry only the fast part
    of the error (:func:`pseudorange_split`): the slow part is the per-satellite states.
    """
    from oins.sensors.gnss.receiver import SYSTEM_ID

    cols = np.flatnonzero(meas.tracked[k] & np.isfinite(meas.pr_m[k]))
    models, sats = [], []
    if cols.size and cfg.pseudorange:
        glo = meas.system[cols] == SYSTEM_ID["GLONASS"]
        # per-satellite errors only: the common model errors are states
        white, slow = pseudorange_split(meas, k, cols, cfg)
        sig = white if sat_states else np.hypot(white, slow)
        R = np.diag(sig**2)
        m = PseudorangeModel(meas.sat_pos_m[k, cols], meas.pr_corrected_m[k, cols], glo, R * cfg.pr_sigma_scale**2,
                             meas.iono_corr_m[k, cols], meas.tropo_corr_m[k, cols], cols)
        m.R_gate = R
        models.append(m)
        sats.append(cols)
    rc = cols[np.isfinite(meas.rate_mps[k, cols])] if cols.size else cols
    if rc.size and cfg.pseudorange_rate:
        z = meas.rate_mps[k, rc] + meas.sat_clock_rate_mps[k, rc]
        R = np.diag(meas.sigma_rate_mps[k, rc] ** 2)
        m = RangeRateModel(meas.sat_pos_m[k, rc], meas.sat_vel_mps[k, rc], z, R * cfg.rate_sigma_scale**2, rc)
        m.R_gate = R
        models.append(m)
        sats.append(rc)
    if baro is not None and cfg.baro:
        models.append(BaroHeightModel(float(baro.held_at([meas.t_s[k]])[0]), cfg.baro_sigma_m))
        sats.append(np.array([-1]))
    return models, sats


def _init_clock(filt: ErrorStateFilter, models) -> None:
    """Set the nominal clock states from the first epoch's residuals (medians); the baro bias
    starts at zero (its large initial sigma covers the day's QNH and temperature errors)."""
    nom = filt.nominal
    for m in models:
        if isinstance(m, PseudorangeModel):
            r = m.predict(nom) - m.z
            gps = ~m.glonass
            b = np.median(r[gps]) if gps.any() else np.median(r)
            nom.clock_bias_m -= float(b)
            if m.glonass.any() and gps.any():
                nom.isb_m -= float(np.median(r[m.glonass] - b))
        elif isinstance(m, RangeRateModel):
            nom.clock_drift_mps -= float(np.median(m.predict(nom) - m.z))
    nom._cache.clear()


#: Measurement kinds counted per recorded epoch (``FilterResult.n_used`` columns).
ROW_KINDS = ("pr", "rate", "baro", "cam", "radalt")


def run_filter(imu, meas, nav0: NavState, ellipsoid: earth.Ellipsoid, cfg, P0, imu_psd, clock_psd, baro=None,
               progress=None, aiding=(), P_misalign=None) -> FilterResult:
    """The filter's loop with BLAS on one thread: its matrices (a few hundred states) gain
    nothing from threads, and on a loaded machine threaded BLAS spins (60x slower measured:
    a 160 x 160 triple product took 93 ms instead of 1.6 ms). See :func:`_run_filter`."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return _run_filter(imu, meas, nav0, ellipsoid, cfg, P0, imu_psd, clock_psd, baro, progress, aiding, P_misalign)


def _run_filter(imu, meas, nav0: NavState, ellipsoid: earth.Ellipsoid, cfg, P0, imu_psd, clock_psd, baro=None,
                progress=None, aiding=(), P_misalign=None) -> FilterResult:
    """Fly the filter over the IMU record, the GNSS epochs and the aiding sources, in time order.

    Parameters
    ----------
    imu : ImuData (edges from ``meas.t_s[0]``); meas : GnssMeasurements; nav0 : NavState at ``imu.t_s[0]``
    cfg : FilterConfig; P0 : (N_X, N_X); imu_psd : (12, 12); clock_psd : (S_b, S_d)
    baro : BaroData or None (baro rows when ``cfg.baro``)
    aiding : sources of other rows (camera, radar altimeter), each with ``times_s`` (its
        update instants, on IMU interval edges), optionally ``blocks()`` (extra state blocks:
        a dict of :class:`Nominal` fields plus ``"P_calib"`` (6, 6), ``"calib_psd"`` (6,),
        ``"radalt_gm"`` ((sigma m, tau s or a function of the ground speed))),
        and ``update(t_s, filt, apply)``, which builds its models from ``filt.nominal`` and
        calls ``apply(models, ids)`` (gate, Joseph update, feedback; ``ids`` per model map its
        rows to what they measure, for the rejection log) and may start or drop landmarks.
        Aiding updates do not wait for the GNSS clock to be initialized.
    P_misalign : (6, 6) prior of the IMU misalignment states (gyro, accelerometer triads, rad^2),
        or None: no such states (the misalignment then has to hide in the scale-factor sigmas)

    Every noise and error model is the filter's own (``cfg``: datasheet values), never the
    simulator's: the common iono / tropo states use :func:`common_model_sigmas` and the
    correlation times of ``cfg``. With ``cfg.satellite_bias_states``, one
    pseudorange-error state per satellite column is added (``P0`` stays (N_X, N_X): those
    states start when their satellite is acquired). The solution is recorded at the GNSS
    epochs, after every update at that instant.
    """
    t_imu = np.asarray(imu.t_s, float)
    t_g = np.asarray(meas.t_s, float)
    if abs(t_imu[0] - t_g[0]) > 1e-9:
        raise ValidationError("imu.t_s[0]", f"the first GNSS epoch ({t_g[0]} s)", t_imu[0])
    t_g = t_g[t_g <= t_imu[-1] + 1e-9]
    sat_states = bool(cfg.satellite_bias_states)
    S = len(meas.prn) if sat_states else 0
    blocks = {}
    for a in aiding:
        blocks.update(getattr(a, "blocks", dict)())
    P_cal = blocks.pop("P_calib", None)
    calib_psd = blocks.pop("calib_psd", None)
    radalt_gm = blocks.pop("radalt_gm", None)
    n_wave = int(cfg.max_wave_satellites) if cfg.integrity else 0
    if n_wave:
        blocks.update(wave_m=np.zeros((n_wave, 3)), wave_sat=np.full(n_wave, -1))
    n_sis = S if cfg.satellite_sis_states else 0
    nom0 = Nominal(nav0, ellipsoid, sat_bias_m=np.zeros(S) if sat_states else None,
                   sis_m=np.zeros(n_sis) if n_sis else None, imu_misalignment=P_misalign is not None, **blocks)
    P0 = linalg.block_diag(np.asarray(P0, float), np.zeros((S, S)), np.zeros((n_sis, n_sis)),
                           np.zeros((3 * n_wave, 3 * n_wave)),
                           np.eye(nom0.n_radalt) * (radalt_gm[0] ** 2 if nom0.n_radalt else 0.0),
                           np.zeros((0, 0)) if P_misalign is None else check_covariance(np.asarray(P_misalign, float),
                                                                                        "P_misalign"),
                           np.zeros((nom0.n_map, nom0.n_map)),
                           np.asarray(P_cal, float) if nom0.n_calib else np.zeros((0, 0)),
                           np.zeros((3 * nom0.n_landmarks, 3 * nom0.n_landmarks)))
    filt = ErrorStateFilter(nom0, P0, imu_psd, clock_psd,
                            cfg.isb_random_walk_m_sqrts**2, cfg.baro_bias_random_walk_m_sqrts**2, cfg.gate_probability,
                            tuple(zip(common_model_sigmas(cfg), (cfg.iono_tau_s, cfg.tropo_tau_s))),
                            cfg.satellite_bias_tau_s)
    if nom0.n_calib and calib_psd is not None:
        filt.calib_psd = np.asarray(calib_psd, float)
    if radalt_gm is not None:
        filt.radalt_gm = tuple(radalt_gm)
    filt.sis_gm = (cfg.sis_sigma_m, cfg.sis_tau_s)
    filt.wave_accel_psd = cfg.wave_accel_psd_m2ps5
    ilog = IntegrityLog()
    monitor = None
    if cfg.integrity:
        from oins.fusion.gnss_integrity import GnssIntegrityMonitor

        monitor = GnssIntegrityMonitor(cfg, meas, ilog, filt.w_threshold)
    reacq = None
    if cfg.reacquisition:
        from oins.fusion.reacquisition import Reacquisition

        tilt, head = math.radians(cfg.initial_tilt_sigma_deg), math.radians(cfg.initial_heading_sigma_deg)
        reacq = Reacquisition(cfg.reacquisition_gap_s, cfg.reacquisition_window_s, cfg.gate_probability, ilog,
                              (tilt, tilt, head))
    was_tracked = np.zeros(S, bool)
    sd = Strapdown(ellipsoid, "free")
    n = len(t_g)
    rec = {"t": [], "lat": [], "lon": [], "h": [], "v": [], "q": []}
    sigma = np.empty((n, N_X))
    clock = np.empty((n, 4))
    n_used = np.zeros((n, len(ROW_KINDS)), int)
    protection = np.full((n, 2), np.nan)
    n_rej = np.zeros(n, int)
    P_nees = np.empty((n, 9, 9))
    sensor = np.empty((n, 12))
    misalign = np.full((n, 12), np.nan) if nom0.n_misalign else None
    calib = np.full((n, 12), np.nan)
    W = nom0.n_wave
    wave_sat = np.full((n, W), -1)
    wave_est = np.full((n, W, 3), np.nan)
    wave_sig = np.full((n, W, 3), np.nan)
    rejections: list[Rejection] = []
    state = {"carry": (None, None), "k": 0}
    clock_ready = False
    edge = lambda t: int(np.searchsorted(t_imu, t + 1e-9, side="right") - 1)  # noqa: E731

    def apply(models, ids=None) -> UpdateInfo:
        """Gate + update + feedback with ``models``; counts go to the next recorded epoch."""
        before = filt.nominal.nav
        dx, info = filt.update(models)
        filt.feedback(dx)
        after = filt.nominal.nav
        carry = state["carry"]
        if carry[1] is not None:  # keep the extrapolation memory consistent with the corrected state
            d = np.array([after.lat_rad - before.lat_rad, after.h_m - before.h_m,
                          *(np.asarray(after.v_n_mps) - np.asarray(before.v_n_mps))])
            state["carry"] = (carry[0], tuple(float(a) for a in np.asarray(carry[1]) + d))
        k = min(state["k"], n - 1)
        by_kind = {m.kind: (m, None if ids is None else i) for m, i in zip(models, ids or [None] * len(models))}
        for kind, i, w in info.rejected:
            who = by_kind[kind][1]
            rejections.append(Rejection(float(filt.t_s), kind, int(who[i]) if who is not None else -1, w))
            log.debug("filter: t = %.1f s, %s row %d rejected (w = %.1f)", filt.t_s, kind, i, w)
        for kind, c in info.used.items():
            n_used[k, ROW_KINDS.index(kind)] += c
        n_rej[k] += len(info.rejected)
        return info

    def record(k: int) -> None:
        nav = filt.nominal.nav
        rec["t"].append(float(t_g[k]))
        rec["lat"].append(nav.lat_rad)
        rec["lon"].append(nav.lon_rad)
        rec["h"].append(nav.h_m)
        rec["v"].append(np.asarray(nav.v_n_mps, float).copy())
        rec["q"].append(np.asarray(nav.q_nb_wxyz, float).copy())
        sigma[k] = np.sqrt(np.diag(filt.P)[:N_X])
        P_nees[k] = filt.P[np.ix_(NEES_IDX, NEES_IDX)]
        nm = filt.nominal
        clock[k] = (nm.clock_bias_m, nm.clock_drift_mps, nm.isb_m, nm.baro_bias_m)
        sensor[k] = np.concatenate([filt.bg, filt.kg, filt.ba, filt.ka])
        if misalign is not None:
            misalign[k] = np.concatenate([filt.mg, filt.ma, np.sqrt(np.diag(filt.P)[nm.block("misalign")])])
        if nm.n_calib:
            cal = np.arange(filt.n)[nm.block("calib")]
            calib[k] = np.concatenate([nm.cam_intr_px, rotvec_from_dcm(nm.cam_R), np.sqrt(np.diag(filt.P)[cal])])
        if W:
            wave_sat[k] = nm.wave_sat
            for w in np.flatnonzero(nm.wave_sat >= 0):
                wave_est[k, w] = nm.wave_m[w]
                wave_sig[k, w] = np.sqrt(np.diag(filt.P)[nm.wave_cols(w)])
        if progress is not None and k % max(1, n // 50) == 0:
            progress(k / n)

    # every instant something happens: GNSS epochs (source 0) and the aiding sources' times,
    # grouped by instant: GNSS rows first, then the aiding sources in their order
    events: dict[int, list] = {}
    key = lambda t: int(round(t * 1e6))  # noqa: E731  (microsecond instants)
    for k, t in enumerate(t_g):
        events.setdefault(key(t), []).append((0, k))
    for j, a in enumerate(aiding):
        ta = np.asarray(a.times_s, float)
        for t in ta[(ta >= t_g[0] - 1e-9) & (ta <= t_imu[-1] + 1e-9)]:
            events.setdefault(key(t), []).append((1 + j, -1))
    t_prev = float(t_g[0])
    for us in sorted(events):
        t_ev = us * 1e-6
        if t_ev > t_prev + 1e-9:
            i_start, i_end = edge(t_prev), edge(t_ev)
            n_sub = max(1, int(round((t_ev - t_prev) / cfg.propagation_step_s)))
            bounds = np.unique(np.linspace(i_start, i_end, n_sub + 1).round().astype(int))
            for i0, i1 in zip(bounds[:-1], bounds[1:]):
                dt = np.diff(t_imu[i0:i1 + 1])
                dth, dv = filt.correct_increments(dt, imu.dtheta_rad[i0:i1], imu.dv_mps[i0:i1])
                nav = filt.nominal.nav
                carry = state["carry"]
                sol = sd.run(nav, t_imu[i0:i1 + 1], dth, dv, prev_increments=carry[0], prev_state=carry[1])
                state["carry"] = segment_carry(sol, dth, dv)
                T = float(t_imu[i1] - t_imu[i0])
                filt.propagate(nav, dv.sum(axis=0) / T, dth.sum(axis=0) / T, T)
                nm = filt.nominal
                # the clock bias follows its drift; the Gauss-Markov states decay
                filt.nominal = replace(nm, nav=sol.state(len(sol) - 1),
                                       clock_bias_m=nm.clock_bias_m + nm.clock_drift_mps * T,
                                       iono_scale=nm.iono_scale * math.exp(-T / cfg.iono_tau_s),
                                       tropo_scale=nm.tropo_scale * math.exp(-T / cfg.tropo_tau_s),
                                       sat_bias_m=None if nm.sat_bias_m is None
                                       else nm.sat_bias_m * math.exp(-T / cfg.satellite_bias_tau_s),
                                       sis_m=None if nm.sis_m is None else nm.sis_m * math.exp(-T / cfg.sis_tau_s),
                                       radalt_bias_m=None if nm.radalt_bias_m is None
                                       else nm.radalt_bias_m * math.exp(-T / filt.radalt_tau_s()),
                                       wave_m=None if nm.wave_m is None else _wave_step(nm.wave_m, T), _cache={})
            t_prev = t_ev
        group = sorted(events[us])
        epoch = next((k for src, k in group if src == 0), None)
        if epoch is not None:
            k = epoch
            state["k"] = k
            models, sats = epoch_models(meas, k, cfg, baro, sat_states)
            if sat_states:
                cols = np.flatnonzero(meas.tracked[k] & np.isfinite(meas.pr_m[k]))
                if cols.size:
                    slow = pseudorange_split(meas, k, cols, cfg)[1]
                    for c, sg in zip(cols, slow):
                        if not was_tracked[c]:
                            filt.reset_satellite(c, max(sg, 1e-3))
                            if filt.nominal.n_sis:
                                filt.start_sis(c)
                        else:
                            filt.sat_sigma_m[c] = max(sg, 1e-3)
                for c in np.flatnonzero(was_tracked):
                    if c not in cols:
                        filt.drop_satellite(c)
                        if filt.nominal.n_sis:
                            filt.drop_sis(c)
                was_tracked[:] = False
                was_tracked[cols] = True
            if models and not clock_ready and any(isinstance(m, PseudorangeModel) for m in models):
                _init_clock(filt, models)
                clock_ready = True
            if monitor is not None:
                monitor.jamming(k, float(t_g[k]))
            if clock_ready and models:
                if reacq is not None and reacq.step(filt, models, float(t_g[k]),
                                                    excluded=monitor is not None and monitor.excluded):
                    if monitor is not None:
                        monitor.hold_spoofing(float(t_g[k]) + cfg.reacquisition_window_s)
                use = monitor.screen(filt, models, sats, k, float(t_g[k])) if monitor is not None else models
                ids = [s for m, s in zip(models, sats) if any(m is u for u in use)]
                info = apply(use, ids) if use else None
                if monitor is not None:
                    cols = np.flatnonzero(meas.tracked[k] & np.isfinite(meas.pr_m[k]))
                    if not monitor.excluded:
                        monitor.after_update(filt, models, info, float(t_g[k]), cols,
                                             lambda c: max(float(pseudorange_split(meas, k, [c], cfg)[1][0]), 1e-3))
                    protection[k] = monitor.protection_levels(filt, use)
        else:
            # aiding rows between epochs count towards the next epoch's record
            state["k"] = int(np.searchsorted(t_g, t_ev - 1e-9))
        for src, _ in group:
            if src > 0:
                aiding[src - 1].update(t_ev, filt, apply)
        if epoch is not None:
            record(epoch)
    if progress is not None:
        progress(1.0)
    q = np.asarray(rec["q"])
    q = q * np.where(q[:, :1] < 0, -1.0, 1.0)
    sol = NavSolution(np.asarray(rec["t"]), np.asarray(rec["lat"]), np.asarray(rec["lon"]), np.asarray(rec["h"]),
                      np.asarray(rec["v"]), q)
    return FilterResult(sol, sigma, clock, n_used, n_rej, rejections, P_nees, sensor, calib, protection, ilog,
                        monitor.stats if monitor is not None else {}, (wave_sat, wave_est, wave_sig), misalign)


def _wave_step(wave_m, T: float) -> np.ndarray:
    """Wave-error states (W, 3) carried over ``T`` s: ``e += e' T + e'' T^2 / 2``, ``e' += e'' T``."""
    w = np.array(wave_m, float, copy=True)
    w[:, 0] += w[:, 1] * T + 0.5 * w[:, 2] * T**2
    w[:, 1] += w[:, 2] * T
    return w


__all__ = ["ErrorStateFilter", "FilterResult", "Rejection", "run_filter", "epoch_models", "check_covariance",
           "NEES_IDX"]
