"""Strapdown inertial mechanization on the ellipsoid (n = ENU, b = right-forward-up).

Continuous-time model (the reference the discrete loop implements, and the nonlinear
model the error-state Jacobians of :mod:`oins.fusion.error_model` are checked against)::

    C_nb'  = C_nb [omega_ib_b x] - [omega_in_n x] C_nb,   omega_in_n = omega_ie_n + omega_en_n
    v_n'   = C_nb f_ib_b - (2 omega_ie_n + omega_en_n) x v_n + g_n,   g_n = [0, 0, -gamma(lat, h)]
    lat'   = v_N / (M + h),   lon' = v_E / ((N + h) cos lat),   h' = v_U

``gamma`` is the Somigliana normal gravity with height (:func:`oins.earth.gravity_somigliana`),
the same model as the trajectory generator.

Discrete update per IMU interval ``k`` (increments ``dtheta_k``, ``dv_k``, step ``T``):

* attitude (quaternion ``q_nb``, Hamilton, wxyz): body rotation vector with the two-sample
  coning correction ``alpha = dtheta_k + dtheta_{k-1} x dtheta_k / 12``;
  ``q_nb <- q(-zeta) * q_nb * q(alpha)`` with the navigation-frame rotation
  ``zeta = omega_in_n(mid) T``;
* velocity: ``dv_b = dv_k + dtheta_k x dv_k / 2 + (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12``
  (rotation compensation + two-sample sculling), ``v <- v + (I - [zeta x]/2) C_nb(k) dv_b
  + (g_n - (2 omega_ie + omega_en) x v)(mid) T``;
* position: trapezoid of the velocities with the radii at mid-interval.

"mid" quantities are extrapolated from the last two epochs (second order). Vertical
channel modes:

* ``"free"``: pure inertial (unstable, time constant ~ sqrt(R / 2 g) ~ 9.5 min);
* ``"baro"``: second-order damping loop on a baro height ``h_B``:
  ``h' = v_U - k1 (h - h_B)``, ``v_U' = a_U - k2 (h - h_B)``;
* ``"external"``: the seed's two-channel INS (seed 2.1): ``h`` and ``v_U`` are taken from
  outside (baro, radar altimeter, GNSS) at every step.

The coning/sculling corrections and the body quaternion increments do not depend on the
navigation state and are computed for the whole record at once (numpy); the loop itself
works on plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from oins import earth
from oins.errors import InputError, ValidationError
from oins.rotations import C_nb_from_euler, dcm_from_quat, euler_from_C_nb, quat_from_dcm

VERTICAL_MODES = ("free", "baro", "external")

#: Column names of ``free_inertial.csv``.
NAV_COLUMNS = ("t_s", "lat_deg", "lon_deg", "h_m", "v_e_mps", "v_n_mps", "v_u_mps",
               "roll_deg", "pitch_deg", "heading_deg")


@dataclass
class NavState:
    """Navigation solution at one epoch.

    lat_rad, lon_rad, h_m : geodetic position; v_n_mps : (3,) ENU velocity, m/s;
    q_nb_wxyz : (4,) body-to-ENU attitude quaternion.
    """

    lat_rad: float
    lon_rad: float
    h_m: float
    v_n_mps: np.ndarray
    q_nb_wxyz: np.ndarray

    @property
    def C_nb(self) -> np.ndarray:
        return dcm_from_quat(self.q_nb_wxyz)


def state_from_truth(traj, index: int = 0, attitude_error_rad=(0.0, 0.0, 0.0), velocity_error_mps=(0.0, 0.0, 0.0),
                     position_error_m=(0.0, 0.0, 0.0)) -> NavState:
    """Initial state from the truth at ``index`` with initial errors.

    attitude_error_rad : (roll, pitch, heading) errors, rad (initial alignment, seed 4.1)
    velocity_error_mps : (3,) ENU, m/s; position_error_m : (east, north, up), m
    """
    ell = traj.ellipsoid
    lat = float(traj.lat_rad[index])
    h = float(traj.h_m[index])
    m_m, n_m = earth.radii_of_curvature(lat, ell)
    de, dn, du = position_error_m
    dr, dp, dy = attitude_error_rad
    C = C_nb_from_euler(traj.roll_rad[index] + dr, traj.pitch_rad[index] + dp, traj.heading_rad[index] + dy)
    return NavState(
        lat + dn / (m_m + h), float(traj.lon_rad[index]) + de / ((n_m + h) * math.cos(lat)), h + du,
        np.asarray(traj.v_n_mps[index], float) + np.asarray(velocity_error_mps, float), quat_from_dcm(C),
    )


@dataclass
class NavSolution:
    """Recorded navigation solution.

    t_s : (K,) s; lat_rad, lon_rad, h_m : (K,); v_n_mps : (K, 3) ENU m/s; q_nb_wxyz : (K, 4)
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n_mps: np.ndarray
    q_nb_wxyz: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def C_nb(self) -> np.ndarray:
        """(K, 3, 3) body-to-ENU DCMs."""
        return dcm_from_quat(self.q_nb_wxyz)

    def euler(self):
        """(roll, pitch, heading) arrays, rad."""
        return euler_from_C_nb(self.C_nb)

    def state(self, i: int) -> NavState:
        return NavState(float(self.lat_rad[i]), float(self.lon_rad[i]), float(self.h_m[i]),
                        self.v_n_mps[i].copy(), self.q_nb_wxyz[i].copy())

    def table(self, every: int = 1) -> np.ndarray:
        """Rows of :data:`NAV_COLUMNS`."""
        s = slice(None, None, every)
        r, p, y = euler_from_C_nb(dcm_from_quat(self.q_nb_wxyz[s]))
        return np.column_stack([self.t_s[s], np.degrees(self.lat_rad[s]), np.degrees(self.lon_rad[s]), self.h_m[s],
                                self.v_n_mps[s], np.degrees(r), np.degrees(p), np.degrees(y)])


def mechanization_rhs(lat, lon, h, v_n, C_nb, f_ib_b, omega_ib_b, ellipsoid: earth.Ellipsoid):
    """Continuous-time strapdown equations (module docstring): time derivatives of the state.

    Returns ``(lat_dot, lon_dot, h_dot, v_dot (3,), C_dot (3, 3))`` in rad/s, m/s, m/s^2, 1/s.
    """
    m_m, n_m = earth.radii_of_curvature(lat, ellipsoid)
    w_ie = earth.omega_ie_n(lat, ellipsoid)
    w_en = earth.omega_en_n(lat, h, v_n, ellipsoid)
    g = float(earth.gravity_somigliana(lat, h, ellipsoid))
    w_in = w_ie + w_en
    C_dot = C_nb @ _skew(omega_ib_b) - _skew(w_in) @ C_nb
    v_dot = C_nb @ f_ib_b - np.cross(2.0 * w_ie + w_en, v_n) + np.array([0.0, 0.0, -g])
    return v_n[1] / (m_m + h), v_n[0] / ((n_m + h) * math.cos(lat)), v_n[2], v_dot, C_dot


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _body_increments(dtheta: np.ndarray, dv: np.ndarray, prev_dtheta: np.ndarray, prev_dv: np.ndarray):
    """Coning-corrected body quaternions (K, 4) and sculling-corrected dv (K, 3), vectorized."""
    pth = np.vstack([prev_dtheta[None, :], dtheta[:-1]])
    pdv = np.vstack([prev_dv[None, :], dv[:-1]])
    alpha = dtheta + np.cross(pth, dtheta) / 12.0
    dvb = dv + 0.5 * np.cross(dtheta, dv) + (np.cross(pth, dv) + np.cross(pdv, dtheta)) / 12.0
    ang = np.linalg.norm(alpha, axis=1)
    half = 0.5 * ang
    small = ang < 1e-6
    k = np.where(small, 0.5 - ang * ang / 48.0, np.sin(half) / np.where(small, 1.0, ang))
    q = np.column_stack([np.cos(half), k[:, None] * alpha])
    return q, dvb


class Strapdown:
    """Strapdown mechanization (module docstring).

    Parameters
    ----------
    ellipsoid : oins.earth.Ellipsoid
    vertical : {"free", "baro", "external"}
    baro_natural_freq_radps, baro_damping : float
        Loop of the ``"baro"`` mode: ``k1 = 2 zeta w``, ``k2 = w^2``.
    """

    def __init__(self, ellipsoid: earth.Ellipsoid, vertical: str = "free",
                 baro_natural_freq_radps: float = 0.01, baro_damping: float = 0.7):
        if vertical not in VERTICAL_MODES:
            raise ValidationError("vertical", f"one of {VERTICAL_MODES}", vertical)
        self.ellipsoid = ellipsoid
        self.vertical = vertical
        self.k1 = 2.0 * baro_damping * baro_natural_freq_radps
        self.k2 = baro_natural_freq_radps**2

    def run(self, state0: NavState, t_s, dtheta_rad, dv_mps, h_ext_m=None, v_u_ext_mps=None,
            record_every: int = 1, progress: Callable[[float], None] | None = None,
            prev_increments=None, prev_state=None) -> NavSolution:
        """Integrate increments from ``state0`` (the state at ``t_s[0]``).

        Parameters
        ----------
        t_s : (K + 1,) interval edges, s
        dtheta_rad, dv_mps : (K, 3) body increments
        h_ext_m, v_u_ext_mps : (K + 1,) outside height (m) and vertical speed (m/s) at the
            edges; ``"external"`` uses both, ``"baro"`` uses ``h_ext_m`` (the baro height).
        record_every : int
            Keep every ``record_every``-th epoch (the last epoch is always kept).
        prev_increments : (dtheta (3,), dv (3,)) or None
            Increments of the interval before ``t_s[0]`` (coning/sculling memory); ``None`` = zeros.
        prev_state : (lat_rad, h_m, v_e, v_n, v_u) or None
            Navigation state at the edge before ``t_s[0]`` (mid-interval extrapolation);
            ``None`` = ``state0``. With both given, a flight run segment by segment (each
            segment continuing from the last two edges and the last increments of the
            previous one, see :func:`segment_carry`) reproduces the one-piece run exactly.

        Returns
        -------
        NavSolution at the kept edges.
        """
        from oins.sensors.imu import validate_increments

        validate_increments(t_s, dtheta_rad, dv_mps)
        t = np.asarray(t_s, dtype=float)
        K = len(t) - 1
        if self.vertical == "external" and (h_ext_m is None or v_u_ext_mps is None):
            raise ValidationError("h_ext_m, v_u_ext_mps", "both given for vertical='external'", None)
        if self.vertical == "baro" and h_ext_m is None:
            raise ValidationError("h_ext_m", "the baro height for vertical='baro'", None)
        for name, arr in (("h_ext_m", h_ext_m), ("v_u_ext_mps", v_u_ext_mps)):
            if arr is not None:
                a = np.asarray(arr)
                if a.shape != (K + 1,):
                    raise InputError(f"strapdown: {name} must have shape ({K + 1},), got {a.shape}")
                bad = np.flatnonzero(~np.isfinite(a))
                if bad.size:
                    raise InputError(f"strapdown: {name} is not finite at sample {bad[0]}")
        dth = np.asarray(dtheta_rad, float)
        dvm = np.asarray(dv_mps, float)
        p_th, p_dv = (np.zeros(3), np.zeros(3)) if prev_increments is None else (
            np.asarray(prev_increments[0], float), np.asarray(prev_increments[1], float))
        qb, dvb = _body_increments(dth, dvm, p_th, p_dv)
        ell = self.ellipsoid
        a = ell.a_m
        e2 = ell.e2
        W = ell.omega_ie_radps
        # Somigliana constants (same formula as earth.gravity_somigliana)
        ksom = (ell.b_m * ell.gamma_p_mps2) / (ell.a_m * ell.gamma_e_mps2) - 1.0
        ge = ell.gamma_e_mps2
        msom = W * W * a * a * ell.b_m / ell.gm_m3ps2
        c1 = 2.0 / a * (1.0 + ell.f + msom)
        c2 = 2.0 / a * 2.0 * ell.f
        c3 = 3.0 / (a * a)
        a1e2 = a * (1.0 - e2)
        mode = 0 if self.vertical == "free" else (1 if self.vertical == "baro" else 2)
        k1, k2 = self.k1, self.k2

        lat, lon, h = float(state0.lat_rad), float(state0.lon_rad), float(state0.h_m)
        ve, vn, vu = (float(x) for x in state0.v_n_mps)
        qw, qx, qy, qz = (float(x) for x in state0.q_nb_wxyz)
        hx = np.asarray(h_ext_m, float).tolist() if h_ext_m is not None else None
        vx = np.asarray(v_u_ext_mps, float).tolist() if v_u_ext_mps is not None else None
        if mode == 2:
            h, vu = hx[0], vx[0]
        lat_p, h_p, ve_p, vn_p, vu_p = lat, h, ve, vn, vu
        if prev_state is not None:
            lat_p, h_p, ve_p, vn_p, vu_p = (float(x) for x in prev_state)
        dts = np.diff(t).tolist()
        every = max(1, int(record_every))
        n_rec = K // every + 1 + (1 if K % every else 0)
        rec = np.empty((n_rec, 10))
        rec_t = np.empty(n_rec)
        rec[0] = (lat, lon, h, ve, vn, vu, qw, qx, qy, qz)
        rec_t[0] = t[0]
        ir = 1
        sqrt, sin, cos = math.sqrt, math.sin, math.cos
        report_every = max(1, K // 50)
        rows = zip(range(K), dts, qb.tolist(), dvb.tolist())
        for k, T, (aw, ax, ay, az), (bx, by, bz) in rows:
            # mid-interval extrapolation of position and velocity
            latm = 1.5 * lat - 0.5 * lat_p
            hm = 1.5 * h - 0.5 * h_p
            vem = 1.5 * ve - 0.5 * ve_p
            vnm = 1.5 * vn - 0.5 * vn_p
            vum = 1.5 * vu - 0.5 * vu_p
            sl = sin(latm)
            cl = cos(latm)
            s2 = sl * sl
            w2 = 1.0 - e2 * s2
            w = sqrt(w2)
            rn = a / w + hm
            rm = a1e2 / (w2 * w) + hm
            g = ge * (1.0 + ksom * s2) / w * (1.0 - (c1 - c2 * s2) * hm + c3 * hm * hm)
            wie_n = W * cl
            wie_u = W * sl
            wen_e = -vnm / rm
            wen_n = vem / rn
            wen_u = vem * sl / (cl * rn)
            ze = wen_e * T
            zn = (wie_n + wen_n) * T
            zu = (wie_u + wen_u) * T
            # DCM of q_nb(k)
            xx, yy, zz = qx * qx, qy * qy, qz * qz
            xy, xz, yz = qx * qy, qx * qz, qy * qz
            wx, wy, wz = qw * qx, qw * qy, qw * qz
            dve = (1.0 - 2.0 * (yy + zz)) * bx + 2.0 * (xy - wz) * by + 2.0 * (xz + wy) * bz
            dvn = 2.0 * (xy + wz) * bx + (1.0 - 2.0 * (xx + zz)) * by + 2.0 * (yz - wx) * bz
            dvu = 2.0 * (xz - wy) * bx + 2.0 * (yz + wx) * by + (1.0 - 2.0 * (xx + yy)) * bz
            # rotation of n during the interval: (I - [zeta x]/2) dv_n
            dve2 = dve - 0.5 * (zn * dvu - zu * dvn)
            dvn2 = dvn - 0.5 * (zu * dve - ze * dvu)
            dvu2 = dvu - 0.5 * (ze * dvn - zn * dve)
            # Coriolis + gravity at mid: a = g_n - (2 w_ie + w_en) x v
            ce = wen_e
            cn = 2.0 * wie_n + wen_n
            cu = 2.0 * wie_u + wen_u
            ae = -(cn * vum - cu * vnm)
            an = -(cu * vem - ce * vum)
            au = -(ce * vnm - cn * vem) - g
            lat_p, h_p, ve_p, vn_p, vu_p = lat, h, ve, vn, vu
            ve = ve + dve2 + ae * T
            vn = vn + dvn2 + an * T
            # attitude: q <- q(-zeta) * q * q(alpha)
            rw = qw * aw - qx * ax - qy * ay - qz * az
            rx = qw * ax + qx * aw + qy * az - qz * ay
            ry = qw * ay - qx * az + qy * aw + qz * ax
            rz = qw * az + qx * ay - qy * ax + qz * aw
            he, hn, hu = -0.5 * ze, -0.5 * zn, -0.5 * zu
            qw = rw - he * rx - hn * ry - hu * rz
            qx = rx + he * rw + hn * rz - hu * ry
            qy = ry - he * rz + hn * rw + hu * rx
            qz = rz + he * ry - hn * rx + hu * rw
            nq = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            qw *= nq
            qx *= nq
            qy *= nq
            qz *= nq
            # vertical channel
            if mode == 0:
                vu = vu + dvu2 + au * T
                h = h + 0.5 * (vu_p + vu) * T
            elif mode == 1:
                dh = h - hx[k]
                vu = vu + dvu2 + au * T - k2 * dh * T
                h = h + (0.5 * (vu_p + vu) - k1 * dh) * T
            else:
                h = hx[k + 1]
                vu = vx[k + 1]
            # horizontal position (trapezoid, radii at mid)
            lat = lat + 0.5 * (vn_p + vn) / rm * T
            lon = lon + 0.5 * (ve_p + ve) / (rn * cl) * T
            if (k + 1) % every == 0 or k == K - 1:
                rec[ir] = (lat, lon, h, ve, vn, vu, qw, qx, qy, qz)
                rec_t[ir] = t[k + 1]
                ir += 1
            if progress is not None and k % report_every == 0:
                progress(k / K)
        if progress is not None:
            progress(1.0)
        rec = rec[:ir]
        q = rec[:, 6:10] * np.where(rec[:, 6:7] < 0, -1.0, 1.0)
        return NavSolution(rec_t[:ir], rec[:, 0], rec[:, 1], rec[:, 2], rec[:, 3:6].copy(), q)


def segment_carry(sol: NavSolution, dtheta_rad, dv_mps):
    """``(prev_increments, prev_state)`` to continue after ``sol`` (recorded at every edge) with
    :meth:`Strapdown.run`: the last increments (3,), (3,) of the segment and the state
    ``(lat_rad, h_m, v_e, v_n, v_u)`` at its second-last edge."""
    if len(sol) < 2:
        raise ValidationError("sol", "a segment of at least one interval recorded at every edge", len(sol))
    i = len(sol) - 2
    return ((np.asarray(dtheta_rad[-1], float), np.asarray(dv_mps[-1], float)),
            (float(sol.lat_rad[i]), float(sol.h_m[i]), *(float(x) for x in sol.v_n_mps[i])))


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
    from oins.rotations import rotvec_from_dcm

    phi = -rotvec_from_dcm(np.einsum("kij,klj->kil", C_hat, C))
    return {
        "east_m": east, "north_m": north, "up_m": sol.h_m - h, "v_n_mps": sol.v_n_mps - traj.v_n_mps[idx],
        "attitude_rad": phi, "horizontal_m": np.hypot(east, north),
    }
