"""IMU measurement model: ideal rates from the truth -> delta-theta / delta-v increments with errors.

Error model per axis (seed eq 3, extended)::

    omega_meas = (1 + k_g) * ((I + [m_g x]) omega_ib_b) + b_g + b_g,GM(t) + w_g
    f_meas     = (1 + k_a) * ((I + [m_a x]) f_ib_b)     + b_a + b_a,GM(t) + w_a

* ``b`` constant bias (turn-on bias), ``k`` scale-factor error (dimensionless; presets in ppm),
* ``m`` small misalignment angles of the sensor triad relative to the body axes (rad),
* ``b_GM`` first-order Gauss-Markov bias instability, standard deviation ``sigma`` and
  correlation time ``tau``: ``b[k+1] = exp(-dt/tau) b[k] + sigma sqrt(1 - exp(-2 dt/tau)) n[k]``,
* ``w`` white noise of power spectral density ``ARW^2`` (gyro, rad^2/s) and ``VRW^2``
  (accelerometer, m^2/s^3): the increment of one interval gets ``N(0, ARW^2 dt)``.

The IMU delivers **increments** over each interval ``[t_k, t_k+1]``: ``delta_theta_k =
int omega_meas dt`` (rad) and ``delta_v_k = int f_meas dt`` (m/s), in body axes
(x right wing, y nose, z up). Coning and sculling are *not* compensated inside the IMU
(the strapdown mechanization does it, :mod:`oins.fusion.strapdown`).

Integration of the truth rates inside an interval: the trajectory generator's roll and
pitch rates are smooth cubics within each guidance hold, joined with a continuous slope
at the ticks (:mod:`oins.scenarios.trajectory`), and the ticks fall on scenario-step
nodes. With ``oversample = m >= 2`` (even) the truth is sampled ``m`` times per scenario
step (:func:`oins.scenarios.trajectory.generate`) and each increment is the composite
Simpson rule over the sub-samples inside the interval (exact for cubics; the roll-rate
part of a step is one). The midpoint rule, used while the rates were stepped, left
transient angle errors of up to 4e-7 rad per interval in the rate blends, and through the
strapdown's coning correction 7 mm of free-inertial error after the demo's turn (Simpson:
1e-11 rad). With ``oversample = 1`` the trapezoid of the two end samples is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.signal import lfilter

from oins.errors import InputError, ValidationError

DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0  #: 1 deg/h in rad/s
DEG_PER_SQRT_H = DEG / 60.0  #: 1 deg/sqrt(h) in rad/sqrt(s)
MPS_PER_SQRT_H = 1.0 / 60.0  #: 1 (m/s)/sqrt(h) in m/s/sqrt(s)
G0_MPS2 = 9.80665  #: standard gravity, for "mg" and "ug"
MG = 1e-3 * G0_MPS2
PPM = 1e-6
MRAD = 1e-3

#: Column names of the ``imu`` log (``imu.parquet``).
IMU_COLUMNS = (
    "t_s", "dt_s",
    "dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad",
    "dv_x_mps", "dv_y_mps", "dv_z_mps",
)


def _v3(x) -> np.ndarray:
    a = np.broadcast_to(np.asarray(x, dtype=float), (3,)).copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ImuGrade:
    """One-sigma error magnitudes of an IMU grade, SI units, per axis (x, y, z).

    Attributes
    ----------
    gyro_bias_radps, accel_bias_mps2 : (3,) constant (turn-on) bias
    gyro_scale, accel_scale : (3,) scale-factor error, dimensionless
    gyro_arw_rad_sqrts : (3,) angle random walk, rad/sqrt(s)
    accel_vrw_mps_sqrts : (3,) velocity random walk, m/s/sqrt(s)
    gyro_gm_sigma_radps, accel_gm_sigma_mps2 : (3,) Gauss-Markov bias instability (steady sigma)
    gyro_gm_tau_s, accel_gm_tau_s : (3,) its correlation time, s
    gyro_misalignment_rad, accel_misalignment_rad : (3,) misalignment angles, rad
    """

    name: str
    gyro_bias_radps: np.ndarray
    gyro_scale: np.ndarray
    gyro_arw_rad_sqrts: np.ndarray
    gyro_gm_sigma_radps: np.ndarray
    gyro_gm_tau_s: np.ndarray
    gyro_misalignment_rad: np.ndarray
    accel_bias_mps2: np.ndarray
    accel_scale: np.ndarray
    accel_vrw_mps_sqrts: np.ndarray
    accel_gm_sigma_mps2: np.ndarray
    accel_gm_tau_s: np.ndarray
    accel_misalignment_rad: np.ndarray

    def __post_init__(self):
        for f in self.__dataclass_fields__:
            if f != "name":
                object.__setattr__(self, f, _v3(getattr(self, f)))


def _grade(name, gb_dph, gk_ppm, arw_dpsh, ggm_dph, gtau, gmis_mrad, ab_mg, ak_ppm, vrw, agm_mg, atau, amis_mrad):
    return ImuGrade(
        name=name,
        gyro_bias_radps=gb_dph * DEG_PER_H, gyro_scale=gk_ppm * PPM, gyro_arw_rad_sqrts=arw_dpsh * DEG_PER_SQRT_H,
        gyro_gm_sigma_radps=ggm_dph * DEG_PER_H, gyro_gm_tau_s=gtau, gyro_misalignment_rad=gmis_mrad * MRAD,
        accel_bias_mps2=ab_mg * MG, accel_scale=ak_ppm * PPM, accel_vrw_mps_sqrts=vrw * MPS_PER_SQRT_H,
        accel_gm_sigma_mps2=agm_mg * MG, accel_gm_tau_s=atau, accel_misalignment_rad=amis_mrad * MRAD,
    )


#: Grade presets (one sigma). Columns: gyro bias deg/h, gyro SF ppm, ARW deg/sqrt(h),
#: gyro bias instability deg/h, its tau s, gyro misalignment mrad; accel bias mg,
#: accel SF ppm, VRW (m/s)/sqrt(h), accel bias instability mg, its tau s, accel
#: misalignment mrad. Magnitudes follow the usual grade tables (Groves, "Principles of
#: GNSS, inertial and multisensor integrated navigation", 2nd ed., ch. 4.4).
GRADES: dict[str, ImuGrade] = {
    "ideal": _grade("ideal", 0, 0, 0, 0, 3600, 0, 0, 0, 0, 0, 3600, 0),
    "navigation": _grade("navigation", 0.01, 5, 0.002, 0.003, 3600, 0.02, 0.03, 50, 0.005, 0.01, 3600, 0.02),
    "tactical": _grade("tactical", 1.0, 100, 0.1, 0.3, 600, 0.1, 1.0, 300, 0.05, 0.1, 600, 0.1),
    "mems": _grade("mems", 10.0, 1000, 0.3, 3.0, 300, 1.0, 5.0, 1000, 0.1, 0.5, 300, 1.0),
}


@dataclass(frozen=True)
class ImuErrors:
    """One realization of the IMU errors (what a simulated run uses), SI units, per axis.

    The constant terms are fixed numbers; the Gauss-Markov and white-noise terms are
    statistics (their samples are drawn by :func:`simulate`).
    """

    gyro_bias_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_misalignment_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_arw_rad_sqrts: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_gm_sigma_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_gm_tau_s: np.ndarray = field(default_factory=lambda: np.full(3, 3600.0))
    accel_bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_scale: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_misalignment_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_vrw_mps_sqrts: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_gm_sigma_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_gm_tau_s: np.ndarray = field(default_factory=lambda: np.full(3, 3600.0))

    def __post_init__(self):
        for f in self.__dataclass_fields__:
            v = _v3(getattr(self, f))
            if not np.all(np.isfinite(v)):
                raise ValidationError(f, "finite numbers", v.tolist())
            object.__setattr__(self, f, v)
        for f in ("gyro_gm_tau_s", "accel_gm_tau_s"):
            if np.any(getattr(self, f) <= 0):
                raise ValidationError(f, "> 0 s", getattr(self, f).tolist())
        for f in ("gyro_arw_rad_sqrts", "gyro_gm_sigma_radps", "accel_vrw_mps_sqrts", "accel_gm_sigma_mps2"):
            if np.any(getattr(self, f) < 0):
                raise ValidationError(f, ">= 0", getattr(self, f).tolist())

    def with_(self, **kw) -> "ImuErrors":
        """A copy with some fields replaced."""
        return replace(self, **kw)


def draw_errors(grade: ImuGrade | str, rng: np.random.Generator | None = None) -> ImuErrors:
    """Draw one realization of the constant errors of ``grade``.

    Constant bias, scale factor and misalignment are drawn per axis from ``N(0, sigma^2)``
    with ``rng``; with ``rng=None`` every constant term is set to ``+sigma`` (a
    deterministic worst-case-like unit, used by benchmarks). Noise statistics are copied.
    """
    g = GRADES[grade] if isinstance(grade, str) else grade

    def draw(sigma):
        return sigma.copy() if rng is None else sigma * rng.standard_normal(3)

    return ImuErrors(
        gyro_bias_radps=draw(g.gyro_bias_radps), gyro_scale=draw(g.gyro_scale),
        gyro_misalignment_rad=draw(g.gyro_misalignment_rad), gyro_arw_rad_sqrts=g.gyro_arw_rad_sqrts,
        gyro_gm_sigma_radps=g.gyro_gm_sigma_radps, gyro_gm_tau_s=g.gyro_gm_tau_s,
        accel_bias_mps2=draw(g.accel_bias_mps2), accel_scale=draw(g.accel_scale),
        accel_misalignment_rad=draw(g.accel_misalignment_rad), accel_vrw_mps_sqrts=g.accel_vrw_mps_sqrts,
        accel_gm_sigma_mps2=g.accel_gm_sigma_mps2, accel_gm_tau_s=g.accel_gm_tau_s,
    )


@dataclass
class ImuData:
    """IMU increments.

    Attributes
    ----------
    t_s : (K + 1,) interval edges, s; increment ``k`` covers ``[t_s[k], t_s[k+1]]``
    dtheta_rad : (K, 3) angle increments, body axes, rad
    dv_mps : (K, 3) velocity increments (integrated specific force), body axes, m/s
    """

    t_s: np.ndarray
    dtheta_rad: np.ndarray
    dv_mps: np.ndarray

    def __post_init__(self):
        validate_increments(self.t_s, self.dtheta_rad, self.dv_mps)

    def __len__(self) -> int:
        return len(self.dtheta_rad)

    @property
    def dt_s(self) -> np.ndarray:
        return np.diff(self.t_s)

    def table(self) -> np.ndarray:
        """Rows of :data:`IMU_COLUMNS` (time = end of the interval)."""
        return np.column_stack([self.t_s[1:], np.diff(self.t_s), self.dtheta_rad, self.dv_mps])


def _check_series(name: str, t_s, arrays: dict[str, np.ndarray], n_rows: int | None) -> None:
    t = np.asarray(t_s)
    if t.ndim != 1:
        raise InputError(f"{name}: t_s must have shape (N,), got {t.shape}")
    # (each check looks for the first bad sample only when there is one: the strapdown
    # validates every 0.5 s segment of a filter run)
    finite = np.isfinite(t)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InputError(f"{name}: t_s is not finite at sample {bad[0]} ({t[bad[0]]!r})")
    increasing = np.diff(t) > 0
    if not increasing.all():
        i = np.flatnonzero(~increasing)[0] + 1
        raise InputError(f"{name}: t_s is not strictly increasing at sample {i} ({t[i - 1]!r} -> {t[i]!r})")
    for key, a in arrays.items():
        a = np.asarray(a)
        rows = n_rows if n_rows is not None else len(t)
        if a.ndim != 2 or a.shape != (rows, 3):
            raise InputError(f"{name}: {key} must have shape ({rows}, 3), got {a.shape}")
        finite = np.isfinite(a)
        if not finite.all():
            bad = np.flatnonzero(~np.all(finite, axis=1))
            raise InputError(f"{name}: {key} is not finite at sample {bad[0]} ({a[bad[0]].tolist()})")


def validate_increments(t_s, dtheta_rad, dv_mps) -> None:
    """Raise :class:`InputError` naming the first bad sample (shape, NaN/inf, time order)."""
    t = np.asarray(t_s)
    _check_series("IMU increments", t, {"dtheta_rad": dtheta_rad, "dv_mps": dv_mps}, max(len(t) - 1, 0) if t.ndim == 1 else None)


def validate_rates(t_s, omega_ib_b_radps, f_ib_b_mps2) -> None:
    """Raise :class:`InputError` naming the first bad sample of ideal rate series (N,), (N, 3)."""
    _check_series("IMU input", t_s, {"omega_ib_b_radps": omega_ib_b_radps, "f_ib_b_mps2": f_ib_b_mps2}, None)


def integrate_rates(t_s, omega_ib_b_radps, f_ib_b_mps2, oversample: int = 1, decimation: int = 1):
    """Ideal increments from rate samples.

    Parameters
    ----------
    t_s : (N,) sample times, s (spacing ``T / oversample``)
    omega_ib_b_radps, f_ib_b_mps2 : (N, 3) ideal body rates, rad/s and m/s^2
    oversample : int
        Samples per scenario step (1, or an even number: see the module docstring).
    decimation : int
        Scenario steps per IMU interval (IMU rate = scenario rate / decimation).

    Returns
    -------
    t_edges : (K + 1,) s; dtheta : (K, 3) rad; dv : (K, 3) m/s
    """
    validate_rates(t_s, omega_ib_b_radps, f_ib_b_mps2)
    if not (isinstance(oversample, (int, np.integer)) and (oversample == 1 or (oversample >= 2 and oversample % 2 == 0))):
        raise ValidationError("oversample", "1 or an even integer", oversample)
    if not (isinstance(decimation, (int, np.integer)) and decimation >= 1):
        raise ValidationError("decimation", "an integer >= 1", decimation)
    t = np.asarray(t_s, dtype=float)
    w = np.asarray(omega_ib_b_radps, dtype=float)
    f = np.asarray(f_ib_b_mps2, dtype=float)
    per = oversample * decimation  # samples per IMU interval
    k = (len(t) - 1) // per
    if k < 1:
        raise InputError(f"IMU input: need at least {per + 1} samples, got {len(t)}")
    edges = t[: k * per + 1 : per]
    if oversample == 1:
        # trapezoid on each step, summed over the decimation
        def integ(x):
            step = 0.5 * (x[1 : k * per + 1] + x[: k * per]) * np.diff(t[: k * per + 1])[:, None]
            return step.reshape(k, per, 3).sum(axis=1)
    else:
        # composite Simpson: pairs (0,1,2), (2,3,4), ... ; (x0 + 4 x1 + x2) 2h / 6
        def integ(x):
            h2 = (t[2 : k * per + 1 : 2] - t[: k * per - 1 : 2])[:, None]
            simp = (x[: k * per - 1 : 2] + 4.0 * x[1 : k * per : 2] + x[2 : k * per + 1 : 2]) * (h2 / 6.0)
            return simp.reshape(k, per // 2, 3).sum(axis=1)
    return edges, integ(w), integ(f)


def _gauss_markov(n: int, dt: np.ndarray, sigma: np.ndarray, tau: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) first-order Gauss-Markov samples at interval starts, stationary from t=0."""
    out = np.zeros((n, 3))
    if not np.any(sigma > 0):
        return out
    drive = rng.standard_normal((n, 3))
    dt0 = float(np.median(dt))
    for i in range(3):
        if sigma[i] == 0:
            continue
        phi = math.exp(-dt0 / tau[i])
        u = sigma[i] * math.sqrt(1.0 - phi * phi) * drive[:, i]
        u[0] = sigma[i] * drive[0, i]  # stationary start
        out[:, i] = lfilter([1.0], [1.0, -phi], u)
    return out


def _misalign(m: np.ndarray) -> np.ndarray:
    """I + [m x] for small misalignment angles (3,)."""
    return np.array([[1.0, -m[2], m[1]], [m[2], 1.0, -m[0]], [-m[1], m[0], 1.0]])


def apply_errors(
    t_edges, dtheta_ideal, dv_ideal, errors: ImuErrors, rng: np.random.Generator | None = None
) -> ImuData:
    """Add the errors of ``errors`` to ideal increments.

    ``rng`` draws the Gauss-Markov and white-noise samples (required when any of them is
    non-zero). Returns :class:`ImuData`.
    """
    validate_increments(t_edges, dtheta_ideal, dv_ideal)
    t = np.asarray(t_edges, dtype=float)
    dt = np.diff(t)
    e = errors
    noisy = any(np.any(x > 0) for x in (e.gyro_arw_rad_sqrts, e.gyro_gm_sigma_radps, e.accel_vrw_mps_sqrts, e.accel_gm_sigma_mps2))
    if noisy and rng is None:
        raise ValidationError("rng", "an np.random.Generator (the IMU errors include random terms)", None)
    n = len(dt)
    # one child stream per random sequence: the first k samples are the same whatever the
    # record's length (a 10 s run is the start of a 20 s run)
    streams = rng.spawn(4) if rng is not None else [None] * 4

    def one(x, bias, scale, mis, white, gm_sigma, gm_tau, rng_gm, rng_white):
        y = x @ _misalign(mis).T if np.any(mis) else x.copy()
        y *= 1.0 + scale
        b = bias[None, :] + (_gauss_markov(n, dt, gm_sigma, gm_tau, rng_gm) if np.any(gm_sigma > 0) else 0.0)
        y += b * dt[:, None]
        if np.any(white > 0):
            y += white[None, :] * np.sqrt(dt)[:, None] * rng_white.standard_normal((n, 3))
        return y

    dth = one(np.asarray(dtheta_ideal, float), e.gyro_bias_radps, e.gyro_scale, e.gyro_misalignment_rad,
              e.gyro_arw_rad_sqrts, e.gyro_gm_sigma_radps, e.gyro_gm_tau_s, streams[0], streams[1])
    dv = one(np.asarray(dv_ideal, float), e.accel_bias_mps2, e.accel_scale, e.accel_misalignment_rad,
             e.accel_vrw_mps_sqrts, e.accel_gm_sigma_mps2, e.accel_gm_tau_s, streams[2], streams[3])
    return ImuData(t, dth, dv)


def simulate(traj, errors: ImuErrors | None = None, rng: np.random.Generator | None = None,
             oversample: int = 1, decimation: int = 1) -> ImuData:
    """IMU increments of a trajectory.

    Parameters
    ----------
    traj : oins.scenarios.trajectory.Trajectory
        Truth, generated with ``oversample`` samples per scenario step.
    errors : ImuErrors, optional
        Default: ideal (no errors).
    rng : np.random.Generator, optional
        Needed when ``errors`` has random terms.
    oversample, decimation : int
        See :func:`integrate_rates`.
    """
    edges, dth, dv = integrate_rates(traj.t_s, traj.omega_ib_b_radps, traj.f_ib_b_mps2, oversample, decimation)
    return apply_errors(edges, dth, dv, errors or ImuErrors(), rng)
