"""Measurement models of the tightly coupled filter (:mod:`oins.fusion.filter`).

Every model is an object built from one epoch's data; calling it on the filter's nominal
state returns ``(residual (m,), H (m, N_X), R (m, m))`` with the residual **predicted minus
measured** (the seed's "INS-predicted minus receiver" measurement vector, section 3.1), so
that ``residual = H dx + v`` for the error state ``dx = computed - true`` of
:data:`oins.fusion.error_model` plus the filter's clock / baro states. Each model also has
``predict(nominal)``, the nonlinear prediction, so that its analytic ``H`` can be checked
against finite differences of ``predict(apply_error(true, dx))``.

Filter state (N_X = 27): the 21 INS error states of :mod:`oins.fusion.error_model`, then

====  =========  =================================================================
idx   name       definition (computed minus true)
====  =========  =================================================================
21    db         receiver clock bias error, m (``c`` times the clock offset)
22    dd         receiver clock drift error, m/s
23    disb       GLONASS-minus-GPS receiver inter-system bias error, m
24    dbaro      baro altimeter bias error, m (indicated minus true height)
25    diono      relative error of the receiver's ionosphere model common to all
                 satellites (true delay = model (1 + e)); the state is e_hat - e
26    dtropo     the same for the troposphere model
====  =========  =================================================================

State blocks after the 27 core states, in this order (each optional; a block owns its
slice, :meth:`Nominal.block`):

``sat``
    (``Nominal.sat_bias_m`` not None) one state per satellite column ``j`` of the
    receiver: the slowly varying pseudorange error of that satellite (signal-in-space
    error, the per-satellite parts of the iono / tropo model errors), m.
``sis``
    (``Nominal.sis_m`` not None) one more state per satellite column: the signal-in-space part
    of its pseudorange error (broadcast orbit and clock), correlated over hours (Gauss-Markov
    with ``[filter] sis_tau_s``), which the ``sat`` state, correlated over minutes, would
    average away; the ``sat`` state then keeps the per-satellite iono / tropo residuals. It
    runs beside the wave states too (a wave is another error on top of it).
``wave``
    (``Nominal.wave_m`` not None) 3 states per wave-error slot ``w`` (seed eq 19-23): the
    wave-structure pseudorange error of the satellite column ``Nominal.wave_sat[w]`` (-1: the
    slot is free), its rate and its acceleration (m, m/s, m/s^2): ``e(t) = e0 + e1 t + e2 t^2 / 2``
    as the state ``(e, de/dt, d2e/dt2)`` with ``d/dt (e, e', e'') = (e', e'', w)``. A slot is
    started by the wave detector (:mod:`oins.fusion.gnss_integrity`) when a satellite's innovations
    drift and stopped when they recover; its satellite's Gauss-Markov state is stopped meanwhile.
``radalt``
    (``Nominal.radalt_bias_m`` not None) 1 state: the slowly varying error of the radar
    altimeter's map-predicted range (map height error along the track, terrain roughness
    between map nodes that the first return sees and the map does not), m; Gauss-Markov.
``misalign``
    (``Nominal.imu_misalignment`` True) 6 states: the IMU's misalignment left in the corrected
    increments, gyro triad then accelerometer triad, small angles (rad) of each triad's axes
    relative to the body axes as :mod:`oins.sensors.imu` defines them (``omega_hat = (I + [m_g x])
    omega``); random constants. They enter no measurement, only the INS error dynamics
    (:meth:`oins.fusion.filter.ErrorStateFilter.propagate`), so they are the last block that
    evolves in time.
``map``
    (``Nominal.map_bias_m`` not None) one state per map-node slot: the onboard height map's
    error (the map's height above the ground it maps, m) at a node of a lattice, the field
    between nodes bilinear (:mod:`oins.fusion.map_field`); constants, started and dropped with
    the landmarks that need them. A landmark starts on the map corrected by the field
    (:func:`oins.fusion.camera_model.initialize_landmark`).
``calib``
    (``Nominal.cam_intr_px`` not None) 6 camera calibration errors: focal length,
    principal point u, v (estimated minus true, px), then the boresight error (rad):
    ``C_bc_hat = C_bc_true Rot(dtheta)`` (camera axes; ``Nominal.cam_R`` is the estimated
    correction ``Rot(theta_hat)`` applied on the right of the nominal mount).
``landmark``
    (``Nominal.landmark_e_m`` not None) 3 states per landmark slot: ECEF position error
    of the reference point, m (see :mod:`oins.fusion.camera_model`).

The common model errors are states because they are common to every satellite and
correlated over tens of minutes: as white noise the filter would average them away and
become overconfident. What is left per satellite (code noise, multipath, the independent
parts of the model errors, signal-in-space) is the rows' ``R``.

The camera (pixel) rows of the optical channel would be one more model of this kind
(landmark line of sight predicted from the nominal pose minus the measured pixel, H on the
position and attitude columns); they are not part of this module yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from oins import earth
from oins.fusion import error_model as em
from oins.fusion.strapdown import NavState
from oins.rotations import dcm_from_quat, quat_from_dcm

N_X = 27
ICB, ICD, IISB, IBARO, IIONO, ITROPO = 21, 22, 23, 24, 25, 26
#: Position error columns (east, north, up) in the state vector.
IPOS3 = np.array([em.IE, em.IN, em.IH])
STATE_NAMES = em.STATE_NAMES + ("clock_bias_m", "clock_drift_mps", "glonass_isb_m", "baro_bias_m", "iono_scale",
                                 "tropo_scale")


@dataclass
class Nominal:
    """What the measurements depend on: the navigation state and the nominal non-INS states.

    nav : NavState (geodetic position on ``ellipsoid``, ENU velocity, body-to-ENU attitude)
    clock_bias_m, clock_drift_mps, isb_m : receiver clock bias (m), drift (m/s), GLONASS-minus-GPS bias (m)
    baro_bias_m : indicated-minus-true baro height, m
    iono_scale, tropo_scale : estimated common relative errors of the receiver's iono / tropo models
    sat_bias_m : (S,) estimated per-satellite pseudorange errors, m, or None (no such states)
    sis_m : (S,) estimated signal-in-space errors of the satellites, m, or None
    cam_intr_px : (3,) estimated focal-length and principal-point corrections (px) of the
        nominal camera, or None (no calibration states); cam_R : (3, 3) estimated boresight
        correction (camera axes, right of the nominal ``C_bc``)
    landmark_e_m : (L, 3) ECEF positions of the landmark slots (unused slots hold anything), or None
    radalt_bias_m : estimated map-predicted-minus-measured radar-altimeter range error, m, or None
    map_bias_m : (K,) estimated height errors of the onboard map at its error field's nodes (the
        map's height above the ground, m), or None; map_node : (K, 2) int lattice index of each
        node slot (:data:`oins.fusion.map_field.FREE` where unused)
    wave_m : (W, 3) estimated wave-error states (m, m/s, m/s^2) of the wave slots, or None;
    wave_sat : (W,) int satellite column of each slot, -1 where free
    imu_misalignment : whether the error state has the 6 IMU misalignment states (block
        ``misalign``; their estimates live in the filter, which applies them to the increments)
    """

    nav: NavState
    ellipsoid: earth.Ellipsoid
    clock_bias_m: float = 0.0
    clock_drift_mps: float = 0.0
    isb_m: float = 0.0
    baro_bias_m: float = 0.0
    iono_scale: float = 0.0
    tropo_scale: float = 0.0
    sat_bias_m: np.ndarray | None = None
    sis_m: np.ndarray | None = None
    cam_intr_px: np.ndarray | None = None
    cam_R: np.ndarray | None = None
    landmark_e_m: np.ndarray | None = None
    radalt_bias_m: float | None = None
    map_bias_m: np.ndarray | None = None
    map_node: np.ndarray | None = None
    wave_m: np.ndarray | None = None
    wave_sat: np.ndarray | None = None
    imu_misalignment: bool = False
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_sat(self) -> int:
        return 0 if self.sat_bias_m is None else len(self.sat_bias_m)

    @property
    def n_sis(self) -> int:
        return 0 if self.sis_m is None else len(self.sis_m)

    @property
    def n_calib(self) -> int:
        return 0 if self.cam_intr_px is None else 6

    @property
    def n_misalign(self) -> int:
        return 6 if self.imu_misalignment else 0

    @property
    def n_radalt(self) -> int:
        return 0 if self.radalt_bias_m is None else 1

    @property
    def n_map(self) -> int:
        """Map-node slots (used or not)."""
        return 0 if self.map_bias_m is None else len(self.map_bias_m)

    @property
    def n_wave(self) -> int:
        """Wave-error slots (used or not)."""
        return 0 if self.wave_m is None else len(self.wave_m)

    def wave_cols(self, slot: int) -> np.ndarray:
        """(3,) state indices of wave slot ``slot`` (error, rate, acceleration)."""
        return self.block("wave").start + 3 * int(slot) + np.arange(3)

    def wave_slot_of(self, sat_cols) -> np.ndarray:
        """(m,) wave slot of each satellite column of ``sat_cols`` (-1: none)."""
        cols = np.asarray(sat_cols, int)
        out = np.full(len(cols), -1)
        if self.wave_sat is None:
            return out
        for w, c in enumerate(self.wave_sat.tolist()):
            if c >= 0:
                out[cols == c] = w
        return out

    @property
    def n_landmarks(self) -> int:
        """Landmark slots (used or not)."""
        return 0 if self.landmark_e_m is None else len(self.landmark_e_m)

    def block(self, name: str) -> slice:
        """Slice of the error state owned by block ``name``: "core", "sat", "sis", "wave", "radalt",
        "misalign", "map", "calib" or "landmark" (in this order; the first six are the dynamic part:
        they evolve in time or drive what does; the last three are constants the dynamics do not see)."""
        i_sat = N_X
        i_sis = i_sat + self.n_sat
        i_wave = i_sis + self.n_sis
        i_ra = i_wave + 3 * self.n_wave
        i_mis = i_ra + self.n_radalt
        i_map = i_mis + self.n_misalign
        i_cal = i_map + self.n_map
        i_lm = i_cal + self.n_calib
        return {"core": slice(0, N_X), "sat": slice(i_sat, i_sis), "sis": slice(i_sis, i_wave), "wave": slice(i_wave, i_ra), "radalt": slice(i_ra, i_mis),
                "misalign": slice(i_mis, i_map), "map": slice(i_map, i_cal), "calib": slice(i_cal, i_lm),
                "landmark": slice(i_lm, i_lm + 3 * self.n_landmarks)}[name]

    def landmark_cols(self, slots) -> np.ndarray:
        """(len(slots), 3) state indices of landmark slots ``slots``."""
        i0 = self.block("landmark").start
        return i0 + 3 * np.asarray(slots, int)[:, None] + np.arange(3)

    @property
    def n_states(self) -> int:
        """Length of the error state: N_X plus the optional blocks (satellites, signal in space,
        wave slots, radar altimeter, IMU misalignment, map, calibration, landmarks)."""
        return (N_X + self.n_sat + self.n_sis + 3 * self.n_wave + self.n_radalt + self.n_misalign + self.n_map + self.n_calib
                + 3 * self.n_landmarks)

    def ecef(self):
        """(position (3,) m, velocity (3,) m/s, C_en (3, 3)) in ECEF of the ellipsoid's datum."""
        if "ecef" not in self._cache:
            n = self.nav
            x, y, z = earth.geodetic_to_ecef(n.lat_rad, n.lon_rad, n.h_m, self.ellipsoid)
            C = earth.C_en(n.lat_rad, n.lon_rad)
            self._cache["ecef"] = (np.array([x, y, z], float), C @ np.asarray(n.v_n_mps, float), C)
        return self._cache["ecef"]


def _rotation(phi):
    """exp([phi x]) (3, 3) by Rodrigues."""
    a = float(np.linalg.norm(phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(a) / a * K + (1.0 - math.cos(a)) / a**2 * (K @ K)


def apply_error(nom: Nominal, dx) -> Nominal:
    """The nominal state with the error ``dx`` (N_X,) (computed minus true) added.

    ``apply_error(true, dx)`` is the computed state of error ``dx`` (to first order the
    definitions of :mod:`oins.fusion.error_model`); ``apply_error(computed, -dx)`` is the
    filter's feedback correction. Sensor-error states (7-18) do not enter the nominal.
    """
    dx = np.asarray(dx, float)
    n = nom.nav
    m_m, n_m = earth.radii_of_curvature(n.lat_rad, nom.ellipsoid)
    lat = n.lat_rad + dx[em.IN] / (m_m + n.h_m)
    lon = n.lon_rad + dx[em.IE] / ((n_m + n.h_m) * math.cos(n.lat_rad))
    v = np.asarray(n.v_n_mps, float) + dx[em.IV3]
    C = _rotation(-dx[em.IPHI]) @ dcm_from_quat(n.q_nb_wxyz)
    nav = NavState(float(lat), float(lon), float(n.h_m + dx[em.IH]), v, quat_from_dcm(C))
    cal = dx[nom.block("calib")]
    lm = dx[nom.block("landmark")]
    return replace(nom, nav=nav, clock_bias_m=nom.clock_bias_m + dx[ICB], clock_drift_mps=nom.clock_drift_mps + dx[ICD],
                   isb_m=nom.isb_m + dx[IISB], baro_bias_m=nom.baro_bias_m + dx[IBARO],
                   iono_scale=nom.iono_scale + dx[IIONO], tropo_scale=nom.tropo_scale + dx[ITROPO],
                   sat_bias_m=None if nom.sat_bias_m is None else nom.sat_bias_m + dx[nom.block("sat")],
                   sis_m=None if nom.sis_m is None else nom.sis_m + dx[nom.block("sis")],
                   cam_intr_px=None if nom.cam_intr_px is None else nom.cam_intr_px + cal[:3],
                   cam_R=None if nom.cam_R is None else nom.cam_R @ _rotation(cal[3:]),
                   landmark_e_m=None if nom.landmark_e_m is None else nom.landmark_e_m + lm.reshape(-1, 3),
                   radalt_bias_m=None if nom.radalt_bias_m is None else nom.radalt_bias_m + float(
                       dx[nom.block("radalt")][0]),
                   map_bias_m=None if nom.map_bias_m is None else nom.map_bias_m + dx[nom.block("map")],
                   wave_m=None if nom.wave_m is None else nom.wave_m + dx[nom.block("wave")].reshape(-1, 3), _cache={})


def _check_rows(name, sat_pos_m, meas, R):
    from oins.errors import ValidationError

    m = len(meas)
    if np.shape(sat_pos_m) != (m, 3):
        raise ValidationError(f"{name}.sat_pos_m", f"shape ({m}, 3)", np.shape(sat_pos_m))
    if np.shape(R) != (m, m):
        raise ValidationError(f"{name}.R", f"shape ({m}, {m})", np.shape(R))


class PseudorangeModel:
    """Corrected pseudoranges of one epoch.

    ``predict = |r_sat - r_INS| + b + isb (GLONASS) + e_I I_model + e_T T_model`` with the satellite positions in the
    receive-time ECEF frame (light time and Sagnac rotation applied, as the receiver reports
    them) and ``pr_corrected = pr + c dt_sv - iono_model - tropo_model`` (the receiver's own
    corrections, :attr:`oins.sensors.gnss.receiver.GnssMeasurements.pr_corrected_m`).

    sat_pos_m : (m, 3) ECEF; pr_corrected_m : (m,); glonass : (m,) bool; R : (m, m) m^2;
    iono_m, tropo_m : (m,) the receiver's model delays (None: those states unobserved)
    sat_cols : (m,) int, the satellites' receiver columns (their bias states, when the
        nominal has them)
    """

    kind = "pr"

    def __init__(self, sat_pos_m, pr_corrected_m, glonass, R, iono_m=None, tropo_m=None, sat_cols=None):
        self.sat_pos_m = np.asarray(sat_pos_m, float)
        self.z = np.asarray(pr_corrected_m, float)
        self.glonass = np.asarray(glonass, bool)
        self.R = np.asarray(R, float)
        m = len(self.z)
        self.iono_m = np.zeros(m) if iono_m is None else np.asarray(iono_m, float)
        self.tropo_m = np.zeros(m) if tropo_m is None else np.asarray(tropo_m, float)
        self.sat_cols = np.arange(m) if sat_cols is None else np.asarray(sat_cols, int)
        _check_rows("pseudorange", self.sat_pos_m, self.z, self.R)

    def _common(self, nom):
        out = (nom.clock_bias_m + np.where(self.glonass, nom.isb_m, 0.0) + nom.iono_scale * self.iono_m
               + nom.tropo_scale * self.tropo_m)
        if nom.sat_bias_m is not None:  # (stopped for a satellite with wave states)
            out = out + np.where(nom.wave_slot_of(self.sat_cols) < 0, nom.sat_bias_m[self.sat_cols], 0.0)
        if nom.sis_m is not None:
            out = out + nom.sis_m[self.sat_cols]
        return out + _wave(nom, self.sat_cols, 0)

    def predict(self, nom: Nominal) -> np.ndarray:
        r, _, _ = nom.ecef()
        rho = np.linalg.norm(self.sat_pos_m - r, axis=1)
        return rho + self._common(nom)

    def __call__(self, nom: Nominal):
        r, _, C = nom.ecef()
        d = self.sat_pos_m - r
        rho = np.linalg.norm(d, axis=1)
        u_n = (d / rho[:, None]) @ C  # line of sight in ENU
        H = np.zeros((len(self.z), nom.n_states))
        if nom.sat_bias_m is not None:  # a satellite with wave states has its Gauss-Markov state stopped
            gm = nom.wave_slot_of(self.sat_cols) < 0
            H[np.flatnonzero(gm), N_X + self.sat_cols[gm]] = 1.0
        if nom.sis_m is not None:
            H[np.arange(len(self.z)), nom.block("sis").start + self.sat_cols] = 1.0
        _wave_columns(H, nom, self.sat_cols, 0)
        H[:, IPOS3] = -u_n
        H[:, ICB] = 1.0
        H[:, IISB] = self.glonass
        H[:, IIONO] = self.iono_m
        H[:, ITROPO] = self.tropo_m
        return rho + self._common(nom) - self.z, H, self.R


def _wave(nom: Nominal, sat_cols, order: int) -> np.ndarray:
    """(m,) wave-error state ``order`` (0 error m, 1 rate m/s) of satellites ``sat_cols`` (0 without a slot; 0.0 without wave states or columns)."""
    if nom.wave_m is None or sat_cols is None:
        return 0.0
    out = np.zeros(len(sat_cols))
    slot = nom.wave_slot_of(sat_cols)
    on = slot >= 0
    out[on] = nom.wave_m[slot[on], order]
    return out


def _wave_columns(H, nom: Nominal, sat_cols, order: int) -> None:
    """Set ``H[row, state]`` = 1 for the wave-error state ``order`` of each row's satellite."""
    if nom.wave_m is None or sat_cols is None:
        return
    slot = nom.wave_slot_of(sat_cols)
    for row in np.flatnonzero(slot >= 0):
        H[row, nom.wave_cols(slot[row])[order]] = 1.0


def _dC_en(lat, lon):
    """(d C_en / d lat, d C_en / d lon), each (3, 3)."""
    sp, cp, sl, cl = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    d_lat = np.array([[0.0, -cp * cl, -sp * cl], [0.0, -cp * sl, -sp * sl], [0.0, -sp, cp]])
    d_lon = np.array([[-cl, sp * sl, -cp * sl], [-sl, -sp * cl, cp * cl], [0.0, 0.0, 0.0]])
    return d_lat, d_lon


class RangeRateModel:
    """Pseudorange rates of one epoch, corrected by the satellite clock rate.

    ``predict = u . (v_sat - v_INS) + d`` (``u`` the unit line of sight from the INS
    position, ``v_sat`` in the receive-time ECEF frame, as :func:`oins.sensors.gnss.receiver.geometry`
    forms the true rate) against ``rate + c d(dt_sv)/dt``.

    sat_pos_m, sat_vel_mps : (m, 3) ECEF; rate_corrected_mps : (m,); R : (m, m) (m/s)^2;
    sat_cols : (m,) int receiver columns of the satellites (their wave-error rate states, when
    the nominal has them), or None
    """

    kind = "rate"

    def __init__(self, sat_pos_m, sat_vel_mps, rate_corrected_mps, R, sat_cols=None):
        self.sat_cols = None if sat_cols is None else np.asarray(sat_cols, int)
        self.sat_pos_m = np.asarray(sat_pos_m, float)
        self.sat_vel_mps = np.asarray(sat_vel_mps, float)
        self.z = np.asarray(rate_corrected_mps, float)
        self.R = np.asarray(R, float)
        _check_rows("range rate", self.sat_pos_m, self.z, self.R)

    def predict(self, nom: Nominal) -> np.ndarray:
        r, v, _ = nom.ecef()
        d = self.sat_pos_m - r
        u = d / np.linalg.norm(d, axis=1)[:, None]
        return np.einsum("si,si->s", u, self.sat_vel_mps - v) + nom.clock_drift_mps + _wave(nom, self.sat_cols, 1)

    def __call__(self, nom: Nominal):
        r, v, C = nom.ecef()
        n = nom.nav
        d = self.sat_pos_m - r
        rho = np.linalg.norm(d, axis=1)
        u = d / rho[:, None]
        dv = self.sat_vel_mps - v
        along = np.einsum("si,si->s", u, dv)
        H = np.zeros((len(self.z), nom.n_states))
        H[:, em.IV3] = -(u @ C)
        # line of sight turns with the position: d(u.dv)/dr = -(dv - (u.dv) u)^T / rho
        g_r = -(dv - along[:, None] * u) / rho[:, None]
        H[:, IPOS3] = g_r @ C
        # ENU velocity resolved in ECEF turns with latitude and longitude
        m_m, n_m = earth.radii_of_curvature(n.lat_rad, nom.ellipsoid)
        d_lat, d_lon = _dC_en(n.lat_rad, n.lon_rad)
        vn = np.asarray(n.v_n_mps, float)
        H[:, em.IN] += -(u @ (d_lat @ vn)) / (m_m + n.h_m)
        H[:, em.IE] += -(u @ (d_lon @ vn)) / ((n_m + n.h_m) * math.cos(n.lat_rad))
        H[:, ICD] = 1.0
        _wave_columns(H, nom, self.sat_cols, 1)
        return along + nom.clock_drift_mps + _wave(nom, self.sat_cols, 1) - self.z, H, self.R


class BaroHeightModel:
    """Indicated baro height: ``predict = h_INS + baro_bias`` against ``h_baro`` (m); R (1, 1) m^2."""

    kind = "baro"

    def __init__(self, h_baro_m: float, sigma_m: float):
        self.z = np.array([float(h_baro_m)])
        self.R = np.array([[float(sigma_m) ** 2]])

    def predict(self, nom: Nominal) -> np.ndarray:
        return np.array([nom.nav.h_m + nom.baro_bias_m])

    def __call__(self, nom: Nominal):
        H = np.zeros((1, nom.n_states))
        H[0, em.IH] = 1.0
        H[0, IBARO] = 1.0
        return self.predict(nom) - self.z, H, self.R


def numerical_jacobian(model, nom: Nominal, step=None) -> np.ndarray:
    """Central finite differences of ``model.predict(apply_error(nom, dx))`` at ``dx = 0``, (m, n_states).

    ``step`` (n_states,): default 1 m, 0.01 m/s, 1e-5 rad, 1 m for the clock/baro states (the
    predictions are smooth and nearly linear at those scales), 0.01 px and 1e-5 rad for the
    camera calibration, 1 m for landmarks.
    """
    n = nom.n_states
    if step is None:
        step = np.full(n, 1.0)
        step[em.IV3] = 0.01
        step[em.IPHI] = 1e-5
        cal = np.arange(n)[nom.block("calib")]
        if cal.size:
            step[cal[:3]] = 0.01
            step[cal[3:]] = 1e-5
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = step[j]
        cols.append((model.predict(apply_error(nom, e)) - model.predict(apply_error(nom, -e))) / (2.0 * step[j]))
    return np.stack(cols, axis=1)


__all__ = ["N_X", "ICB", "ICD", "IISB", "IBARO", "IIONO", "ITROPO", "STATE_NAMES", "Nominal", "apply_error", "PseudorangeModel",
           "RangeRateModel", "BaroHeightModel", "numerical_jacobian"]
