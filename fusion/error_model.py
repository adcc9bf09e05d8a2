"""Linear INS error model (seed section 2.1, eq 2-18, re-derived): ``x' = F x + G w``.

State vector (21 states: the seed's 19 of eq 4 in its order, then its two vertical
states of eq 18). All errors are *computed minus true*:

====  ==========  ======================================================================
idx   name        definition
====  ==========  ======================================================================
0     dE          east position error, m: ``(lon_hat - lon) (N + h) cos(lat)`` (seed x1, eq 5)
1     dN          north position error, m: ``(lat_hat - lat) (M + h)`` (seed x2, eq 5)
2     dvE         east velocity error, m/s: ``v_E_hat - v_E``
3     dvN         north velocity error, m/s
4-6   phi_E,N,U   attitude error, rad, of the computed body-to-ENU DCM:
                  ``C_nb_hat = (I - [phi x]) C_nb`` (seed alpha, beta, gamma)
7-9   bg_x,y,z    gyro bias, body axes, rad/s (seed dOmega_X,Y,Z)
10-12 kg_x,y,z    gyro scale-factor error, dimensionless (seed dK_Omega)
13-15 ba_x,y,z    accelerometer bias, body axes, m/s^2 (seed dn_X,Y,Z)
16-18 ka_x,y,z    accelerometer scale-factor error (seed dK_n)
19    dh          height error, m (seed eq 18)
20    dvU         vertical velocity error, m/s (seed eq 18)
====  ==========  ======================================================================

Sensor errors as in seed eq 3: ``omega_hat = (1 + kg) omega_ib_b + bg + w_g``,
``f_hat = (1 + ka) f_ib_b + ba + w_a``. Differences from the seed, on purpose:

* velocity states are the plain ENU velocity errors, not the seed's "modified" errors
  x3, x4 of eq 7 (``x3 = dvE + (V_U/rho_2 + Omega_E tan(lat)) x1 + Omega_H x2``...). With
  plain errors ``dE' = dvE + ...`` keeps small position terms, derived below, instead of
  the seed's ``F13 = F24 = 1``;
* the seed's eq 11 writes ``[F]_{3,6}`` twice (``n_H`` and ``-n_N``: the second is
  ``[F]_{3,7}``, the velocity-east row needs both the north and up tilt), and puts the gyro
  scale-factor terms ``Omega_X C11, Omega_Y C12, ...`` at ``[F]_{8..10, 8..10}`` (the
  gyro-bias rows, which are zero for constant biases): they belong to the attitude rows
  and the scale-factor columns, ``[F]_{5..7, 11..13}``. The sign of the attitude and
  sensor columns follows from the definition of ``phi`` above (the seed's alpha, beta,
  gamma have the opposite sign: its ``[F]_{4,5} = -n_H``, ``[F]_{4,7} = n_E`` are our
  ``F[3, 4] = f_U``, ``F[3, 6] = -f_E``).

Derivation (n = ENU, ``R_M = M + h``, ``R_N = N + h``, ``L`` latitude, ``dL = dN / R_M``)::

    phi'  = -omega_in x phi + d(omega_ie) + d(omega_en) - C_nb (bg + kg*omega_ib_b)
    dv'   = f_n x phi - (2 omega_ie + omega_en) x dv + v x (2 d(omega_ie) + d(omega_en))
            + C_nb (ba + ka*f_ib_b) + [0, 0, -(gamma_L dL + gamma_h dh)]
    dN'   = dvN + v_U dN / R_M - v_N dh / R_M
    dE'   = dvE + (v_U/R_N - v_N tan L/R_M + v_N N_L/(R_N R_M)) dE
            + (v_E tan L/R_M - v_E N_L/(R_N R_M)) dN - v_E dh / R_N
    dh'   = dvU
    d(omega_ie) = omega [0, -sin L, cos L] dL
    d(omega_en) = [-dvN/R_M + v_N (M_L dL + dh)/R_M^2,
                    dvE/R_N - v_E (N_L dL + dh)/R_N^2,
                    dvE tan L/R_N + v_E dL/(R_N cos^2 L) - v_E tan L (N_L dL + dh)/R_N^2]

(``M_L, N_L`` are the latitude derivatives of the radii, ``gamma_L, gamma_h`` those of the
Somigliana gravity.) Vertical channel: ``"free"`` keeps the rows above; ``"baro"`` adds the
damping loop ``dh' = dvU - k1 dh``, ``dvU' = ... - k2 dh`` (baro error as noise);
``"external"`` (the seed's two-channel INS) zeroes rows 19 and 20: ``dh, dvU`` are then the
errors of the outside source, and columns 19-20 of rows 0-18 are the seed's ``B`` of eq
16 (see :func:`control_matrix`).

Noise vector ``w`` (12): gyro white noise (3, rad/s, PSD ARW^2), accelerometer white
noise (3, m/s^2, PSD VRW^2), gyro-bias and accelerometer-bias Gauss-Markov drives (3 + 3).
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth

N_STATES = 21
IE, IN, IVE, IVN = 0, 1, 2, 3
IPHI = slice(4, 7)
IBG = slice(7, 10)
IKG = slice(10, 13)
IBA = slice(13, 16)
IKA = slice(16, 19)
IH, IVU = 19, 20
#: Velocity error rows/columns (E, N, U) in the state vector.
IV3 = np.array([IVE, IVN, IVU])
STATE_NAMES = ("dE_m", "dN_m", "dvE_mps", "dvN_mps", "phiE_rad", "phiN_rad", "phiU_rad",
               "bgx_radps", "bgy_radps", "bgz_radps", "kgx", "kgy", "kgz",
               "bax_mps2", "bay_mps2", "baz_mps2", "kax", "kay", "kaz", "dh_m", "dvU_mps")
N_NOISE = 12


def skew(v) -> np.ndarray:
    """(3, 3) cross-product matrix ``[v x]`` of a (3,) vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])




def gravity_derivatives(lat_rad: float, h_m: float, ellipsoid: earth.Ellipsoid):
    """Partial derivatives of the Somigliana normal gravity: ``(dgamma/dlat (m/s^2/rad), dgamma/dh (1/s^2))``."""
    e = ellipsoid
    s, c = math.sin(lat_rad), math.cos(lat_rad)
    s2 = s * s
    k = (e.b_m * e.gamma_p_mps2) / (e.a_m * e.gamma_e_mps2) - 1.0
    w = math.sqrt(1.0 - e.e2 * s2)
    g0 = e.gamma_e_mps2 * (1.0 + k * s2) / w
    dg0 = e.gamma_e_mps2 * (2.0 * k * s * c / w + (1.0 + k * s2) * e.e2 * s * c / w**3)
    m = e.omega_ie_radps**2 * e.a_m**2 * e.b_m / e.gm_m3ps2
    br = 1.0 - 2.0 / e.a_m * (1.0 + e.f + m - 2.0 * e.f * s2) * h_m + 3.0 * h_m**2 / e.a_m**2
    dbr_dlat = 2.0 / e.a_m * 2.0 * e.f * 2.0 * s * c * h_m
    dbr_dh = -2.0 / e.a_m * (1.0 + e.f + m - 2.0 * e.f * s2) + 6.0 * h_m / e.a_m**2
    return dg0 * br + g0 * dbr_dlat, g0 * dbr_dh


def _radii_and_derivatives(lat, ell):
    s, c = math.sin(lat), math.cos(lat)
    w2 = 1.0 - ell.e2 * s * s
    n = ell.a_m / math.sqrt(w2)
    m = ell.a_m * (1.0 - ell.e2) / w2**1.5
    n_l = n * ell.e2 * s * c / w2
    m_l = 3.0 * m * ell.e2 * s * c / w2
    return m, n, m_l, n_l


def system_matrix(lat_rad: float, h_m: float, v_n_mps, C_nb, f_ib_b_mps2, omega_ib_b_radps,
                  ellipsoid: earth.Ellipsoid, vertical: str = "external",
                  gyro_bias_tau_s=None, accel_bias_tau_s=None, baro_gains=(0.014, 1e-4)) -> np.ndarray:
    """F (21, 21) at one navigation point (module docstring).

    Parameters
    ----------
    lat_rad, h_m : position; v_n_mps : (3,) ENU velocity, m/s; C_nb : (3, 3)
    f_ib_b_mps2, omega_ib_b_radps : (3,) specific force and angular rate, body axes
        (measured, or mean of the current IMU interval)
    vertical : {"free", "baro", "external"}
    gyro_bias_tau_s, accel_bias_tau_s : (3,) or None
        Gauss-Markov correlation times of the bias states; ``None`` = constant biases.
    baro_gains : (k1 1/s, k2 1/s^2) of the ``"baro"`` loop.
    """
    ell = ellipsoid
    v = np.asarray(v_n_mps, float)
    C = np.asarray(C_nb, float)
    fb = np.asarray(f_ib_b_mps2, float)
    wb = np.asarray(omega_ib_b_radps, float)
    ve, vn, vu = v
    L = lat_rad
    sL, cL = math.sin(L), math.cos(L)
    tL = sL / cL
    m0, n0, m_l, n_l = _radii_and_derivatives(L, ell)
    rm, rn = m0 + h_m, n0 + h_m
    W = ell.omega_ie_radps
    w_ie = np.array([0.0, W * cL, W * sL])
    w_en = np.array([-vn / rm, ve / rn, ve * tL / rn])
    w_in = w_ie + w_en
    f_n = C @ fb

    F = np.zeros((N_STATES, N_STATES))
    # linear maps of the rate errors (3 x 21)
    Die = np.zeros((3, N_STATES))
    Die[:, IN] = np.array([0.0, -W * sL, W * cL]) / rm
    Den = np.zeros((3, N_STATES))
    Den[0, IVN] = -1.0 / rm
    Den[0, IN] = vn * m_l / rm**2 / rm
    Den[0, IH] = vn / rm**2
    Den[1, IVE] = 1.0 / rn
    Den[1, IN] = -ve * n_l / rn**2 / rm
    Den[1, IH] = -ve / rn**2
    Den[2, IVE] = tL / rn
    Den[2, IN] = (ve / (rn * cL * cL) - ve * tL * n_l / rn**2) / rm
    Den[2, IH] = -ve * tL / rn**2

    # position
    F[IE, IVE] = 1.0
    F[IE, IE] = vu / rn - vn * tL / rm + vn * n_l / (rn * rm)
    F[IE, IN] = ve * tL / rm - ve * n_l / (rn * rm)
    F[IE, IH] = -ve / rn
    F[IN, IVN] = 1.0
    F[IN, IN] = vu / rm
    F[IN, IH] = -vn / rm
    # attitude
    F[IPHI, IPHI] = -skew(w_in)
    F[IPHI, :] += Die + Den
    F[IPHI, IBG] = -C
    F[IPHI, IKG] = -C * wb[None, :]
    # velocity (E, N, U rows)
    Fv = np.zeros((3, N_STATES))
    Fv[:, IPHI] = skew(f_n)
    Fv[:, IV3] = -skew(2.0 * w_ie + w_en)
    Fv += skew(v) @ (2.0 * Die + Den)
    Fv[:, IBA] = C
    Fv[:, IKA] = C * fb[None, :]
    g_l, g_h = gravity_derivatives(L, h_m, ell)
    Fv[2, IN] += -g_l / rm
    Fv[2, IH] += -g_h
    F[IV3, :] += Fv
    # vertical channel
    if vertical == "free" or vertical == "baro":
        F[IH, IVU] = 1.0
        if vertical == "baro":
            k1, k2 = baro_gains
            F[IH, IH] -= k1
            F[IVU, IH] -= k2
    elif vertical == "external":
        F[IH, :] = 0.0
        F[IVU, :] = 0.0
    else:
        from oins.errors import ValidationError

        raise ValidationError("vertical", "one of ('free', 'baro', 'external')", vertical)
    # sensor error states
    if gyro_bias_tau_s is not None:
        F[IBG, IBG] = -np.diag(1.0 / np.broadcast_to(np.asarray(gyro_bias_tau_s, float), (3,)))
    if accel_bias_tau_s is not None:
        F[IBA, IBA] = -np.diag(1.0 / np.broadcast_to(np.asarray(accel_bias_tau_s, float), (3,)))
    return F


def misalignment_columns(C_nb, rate_b, sensor: str) -> np.ndarray:
    """(3, 3) columns of F on a triad's misalignment ``m`` (rad; the sensor model of
    :mod:`oins.sensors.imu`: ``x_hat = (I + [m x]) x``): the rate error it leaves is
    ``m x x = -[x x] m``, so ``phi' = -C_nb d(omega) -> C_nb [omega x]`` (``sensor = "gyro"``,
    rows phi_E,N,U, ``rate_b`` the angular rate) and ``dv' = C_nb d(f) -> -C_nb [f x]``
    (``"accel"``, rows dvE, dvN, dvU, ``rate_b`` the specific force); body axes in, ENU out."""
    C = np.asarray(C_nb, float)
    S = skew(np.asarray(rate_b, float))
    if sensor == "gyro":
        return C @ S
    if sensor == "accel":
        return -C @ S
    from oins.errors import ValidationError

    raise ValidationError("sensor", "'gyro' or 'accel'", sensor)


def noise_matrix(C_nb, vertical: str = "external") -> np.ndarray:
    """G (21, 12): noise ``w = [gyro white (3), accel white (3), gyro-bias drive (3), accel-bias drive (3)]``."""
    C = np.asarray(C_nb, float)
    G = np.zeros((N_STATES, N_NOISE))
    G[IPHI, 0:3] = -C
    rows = IV3 if vertical != "external" else IV3[:2]
    G[rows, 3:6] = C[: len(rows)]
    G[IBG, 6:9] = np.eye(3)
    G[IBA, 9:12] = np.eye(3)
    return G


def noise_psd(errors) -> np.ndarray:
    """Q (12, 12), the power spectral density of ``w`` from :class:`oins.sensors.imu.ImuErrors`.

    White noise PSD = ARW^2 (rad^2/s), VRW^2 (m^2/s^3); Gauss-Markov drive
    ``2 sigma^2 / tau`` (keeps the bias at its steady sigma).
    """
    q = np.concatenate([
        errors.gyro_arw_rad_sqrts**2, errors.accel_vrw_mps_sqrts**2,
        2.0 * errors.gyro_gm_sigma_radps**2 / errors.gyro_gm_tau_s,
        2.0 * errors.accel_gm_sigma_mps2**2 / errors.accel_gm_tau_s,
    ])
    return np.diag(q)


def control_matrix(F: np.ndarray) -> np.ndarray:
    """The seed's ``B`` (eq 15-16): how the outside vertical errors ``U = [dh, dvU]`` drive states 0-18."""
    return F[:19, [IH, IVU]].copy()


def state_from_imu_errors(errors, initial=None) -> np.ndarray:
    """(21,) error state holding the constant sensor errors of ``errors`` (others from ``initial``)."""
    x = np.zeros(N_STATES) if initial is None else np.array(initial, float)
    x[IBG] = errors.gyro_bias_radps
    x[IKG] = errors.gyro_scale
    x[IBA] = errors.accel_bias_mps2
    x[IKA] = errors.accel_scale
    return x
