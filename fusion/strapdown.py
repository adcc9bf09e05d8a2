"""Strapdown inertial mechanization on the ellipsoid (n = ENU, b = right-forward-up).

Continuous-time model (the reference the discrete update implements, and the nonlinear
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
  ``zeta = omega_in_n(mid) T``, ``q(-zeta) = (1, -zeta / 2)``, normalized;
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

Implementation. The coning/sculling corrections and the body quaternion increments do not
depend on the navigation state and are computed for the whole record at once (numpy).
``Strapdown.run(method=...)`` then integrates either interval by interval on plain floats
(``"loop"``, :func:`_integrate_loop`, the reference) or by windows of about ``_WINDOW_S``
(``"windows"``, :func:`_solve_window`): each interval's update is explicit in the two
edges before it and the intervals are only weakly coupled (Coriolis, transport rate,
gravity gradient: ~1e-4 /s), so fixed-point sweeps over a whole window at once converge,
to the last bit, in 5 or 6 sweeps at 100 Hz; the attitude splits into a body-side product
(prefix products of the coning-corrected quaternions from each window's start, all
windows at once) and the small navigation-frame product swept with the rest. The windows
lie on a grid fixed by the first interval and every sweep is elementwise operations and
prefix sums, so a record cut short gives the first edges of the longer one bit for bit.
The two methods agree to round-off (1e-9 m after 5 min, 1e-6 m after 1.85 h of
tactical-grade data); the windows are about 3x faster per interval from a few hundred
intervals on, the loop faster below (numpy's per-call cost); ``"auto"`` picks by length.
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

#: Longest record that ``method="auto"`` integrates interval by interval
#: (:func:`_integrate_loop`); longer ones go by windows (:func:`_solve_window`). The
#: crossover measured on one core is 200-300 intervals.
_LOOP_MAX = 256
#: Duration of a window, s (2000 intervals at 100 Hz), and its bounds in intervals (longer
#: windows take more sweeps, shorter ones more per-window work). The windows lie on a grid
#: fixed by the first interval, whatever the record's length.
_WINDOW_S = 20.0
_WINDOW_MIN, _WINDOW_MAX = 1024, 4096
#: Intervals per chunk of the body-increment computation (cache-sized arrays).
_CHUNK = 8192
METHODS = ("auto", "loop", "windows")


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


def _mechanization_constants(ell: earth.Ellipsoid):
    """``(a, e2, a (1 - e2), omega_ie, gamma_e, k, c1, c2, c3)``: radii of curvature and the
    Somigliana gravity with height (same formula as :func:`oins.earth.gravity_somigliana`)::

        g = gamma_e (1 + k sin^2) / sqrt(1 - e2 sin^2) (1 - (c1 - c2 sin^2) h + c3 h^2)
    """
    a, W = ell.a_m, ell.omega_ie_radps
    k = (ell.b_m * ell.gamma_p_mps2) / (a * ell.gamma_e_mps2) - 1.0
    m = W * W * a * a * ell.b_m / ell.gm_m3ps2
    return (a, ell.e2, a * (1.0 - ell.e2), W, ell.gamma_e_mps2, k,
            2.0 / a * (1.0 + ell.f + m), 2.0 / a * 2.0 * ell.f, 3.0 / (a * a))


def _qmul(A, B):
    """Hamilton products of component-major quaternions (4, N) (either N may be 1)."""
    aw, ax, ay, az = A
    bw, bx, by, bz = B
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _cross(a, b):
    """Cross products of component-major vectors (3, N) (either N may be 1)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _dot(a, b):
    """Dot products of component-major arrays (m, N) (either N may be 1), in a fixed order."""
    out = a[0] * b[0]
    for i in range(1, len(a)):
        out = out + a[i] * b[i]
    return out


def _rotate(q, v):
    """``C(q / |q|) v`` for component-major quaternions (4, N) and vectors (3, N)::

        C v = ((w^2 - x.x) v + 2 (x.v) x + 2 w (x x v)) / (w^2 + x.x)
    """
    w, x = q[0], q[1:]
    ww = w * w
    xx = _dot(x, x)
    n2 = ww + xx
    return ((ww - xx) / n2) * v + (2.0 * _dot(x, v) / n2) * x + (2.0 * w / n2) * _cross(x, v)


def _body_increments(dtheta: np.ndarray, dv: np.ndarray, prev_dtheta: np.ndarray, prev_dv: np.ndarray):
    """Coning-corrected body quaternions (4, K) and sculling-corrected dv (3, K) of (K, 3)
    increments, component-major."""
    th = dtheta.T
    dvt = dv.T
    n = th.shape[1]
    pth = np.concatenate([prev_dtheta[:, None], th[:, :-1]], axis=1)[:, :n]
    pdv = np.concatenate([prev_dv[:, None], dvt[:, :-1]], axis=1)[:, :n]
    # the four cross products pth x th, th x dv, pth x dv, pdv x th in one batch
    cr = _cross(np.concatenate([pth, th, pth, pdv], axis=1), np.concatenate([th, dvt, dvt, th], axis=1))
    cr = cr.reshape(3, 4, n)
    alpha = th + cr[:, 0] / 12.0
    dvb = dvt + 0.5 * cr[:, 1] + (cr[:, 2] + cr[:, 3]) / 12.0
    ang = np.sqrt(_dot(alpha, alpha))
    half = 0.5 * ang
    small = ang < 1e-6
    k = np.where(small, 0.5 - ang * ang / 48.0, np.sin(half) / np.where(small, 1.0, ang))
    q = np.empty((4, n))
    q[0] = np.cos(half)
    q[1:] = k * alpha
    return q, dvb


def _prefix_products(X, block: int = 8):
    """Inclusive prefix products ``X_0 (x) X_1 (x) ... (x) X_k`` of quaternions (4, ..., N)
    along the last axis (batched over the middle ones).

    Inside blocks of ``block``: one batched product per position, across the blocks; then
    a Hillis-Steele scan of the block totals (log2(N / block) batched products); then one
    batched product. The product tree of element k depends on k alone, so a longer record
    gives its first elements the same bits.
    """
    N = X.shape[-1]
    nb = -(-N // block)
    flat = np.zeros(X.shape[:-1] + (nb * block,))
    flat[0] = 1.0  # identity padding of the last block (exact: q (x) 1 = q)
    flat[..., :N] = X
    Y = np.ascontiguousarray(np.moveaxis(flat.reshape(X.shape[:-1] + (nb, block)), -1, 1))  # (4, block, ..., nb)
    for i in range(1, block):
        Y[:, i] = _qmul(Y[:, i - 1], Y[:, i])
    tot = Y[:, -1].copy()  # (4, ..., nb): block totals
    d = 1
    while d < nb:
        tot[..., d:] = _qmul(tot[..., :-d], tot[..., d:])
        d *= 2
    Y[..., 1:] = _qmul(tot[:, None, ..., :-1], Y[..., 1:])  # the product of the blocks before
    return np.moveaxis(Y, 1, -1).reshape(X.shape[:-1] + (nb * block,))[..., :N]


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
        self._constants = _mechanization_constants(ellipsoid)

    def run(self, state0: NavState, t_s, dtheta_rad, dv_mps, h_ext_m=None, v_u_ext_mps=None,
            record_every: int = 1, progress: Callable[[float], None] | None = None,
            prev_increments=None, prev_state=None, method: str = "auto") -> NavSolution:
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
            previous one, see :func:`segment_carry`) reproduces the one-piece run: exactly
            where both go interval by interval, to round-off otherwise.
        method : {"auto", "loop", "windows"}
            ``"loop"``: interval by interval (:func:`_integrate_loop`); ``"windows"``: by
            windows of fixed-point sweeps (:func:`_solve_window`), faster from a few hundred
            intervals on; ``"auto"``: the loop up to ``_LOOP_MAX`` intervals, else windows.
            The two agree to round-off. With one method, the result at an edge does not
            depend on how far the record goes on (a shorter record gives the first edges of
            a longer one bit for bit); ``"auto"`` keeps that within each of its ranges.

        Returns
        -------
        NavSolution at the kept edges.
        """
        from oins.sensors.imu import validate_increments

        if method not in METHODS:
            raise ValidationError("method", f"one of {METHODS}", method)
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
                finite = np.isfinite(a)
                if not finite.all():
                    raise InputError(f"strapdown: {name} is not finite at sample {np.flatnonzero(~finite)[0]}")
        dth = np.asarray(dtheta_rad, float)
        dvm = np.asarray(dv_mps, float)
        p_th, p_dv = (np.zeros(3), np.zeros(3)) if prev_increments is None else (
            np.asarray(prev_increments[0], float), np.asarray(prev_increments[1], float))
        hx = np.asarray(h_ext_m, float) if h_ext_m is not None else None
        vx = np.asarray(v_u_ext_mps, float) if v_u_ext_mps is not None else None
        lat, lon, h = float(state0.lat_rad), float(state0.lon_rad), float(state0.h_m)
        v = [float(x) for x in state0.v_n_mps]
        if self.vertical == "external":
            h, v[2] = float(hx[0]), float(vx[0])
        start = np.array([lat, h, *v])
        before = start.copy() if prev_state is None else np.array([float(x) for x in prev_state])
        q = np.asarray(state0.q_nb_wxyz, float)
        T = np.diff(t)
        every = max(1, int(record_every))
        kept = np.arange(0, K + 1, every)
        if kept[-1] != K:
            kept = np.append(kept, K)
        rec = np.empty((10, len(kept)))  # lat, lon, h, v_e, v_n, v_u, q_wxyz at the kept edges
        if K == 0:
            rec[:, 0] = (lat, lon, h, *v, *q)
        elif method == "loop" or (method == "auto" and K <= _LOOP_MAX):
            rec[:, 0] = (lat, lon, h, *v, *q)
            qb, dvb = _body_increments(dth, dvm, p_th, p_dv)
            _integrate_loop(self, before, start, lon, q, qb, dvb, T, hx, vx, kept, rec)
        else:
            q = q / math.sqrt(float(q @ q))
            rec[:, 0] = (lat, lon, h, *v, *q)
            self._run_windows(before, start, lon, q, dth, dvm, p_th, p_dv, T, hx, vx, kept, rec, progress)
        if progress is not None:
            progress(1.0)
        q_rec = rec[6:10].T * np.where(rec[6] < 0, -1.0, 1.0)[:, None]
        return NavSolution(t[kept], rec[0].copy(), rec[1].copy(), rec[2].copy(), rec[3:6].T.copy(), q_rec)

    def _run_windows(self, before, start, lon, q, dth, dvm, p_th, p_dv, T, hx, vx, kept, rec, progress):
        """:meth:`run` for a long record: window by window (:func:`_solve_window`)."""
        K = len(T)
        qb = np.empty((4, K))
        dvb = np.empty((3, K))
        for c0 in range(0, K, _CHUNK):  # in cache-sized chunks
            c1 = min(K, c0 + _CHUNK)
            qb[:, c0:c1], dvb[:, c0:c1] = _body_increments(
                dth[c0:c1], dvm[c0:c1], *((p_th, p_dv) if c0 == 0 else (dth[c0 - 1], dvm[c0 - 1])))
        # windows on a grid set by the first interval, so a shorter record is the start of a longer one
        L = int(min(_WINDOW_MAX, max(_WINDOW_MIN, round(_WINDOW_S / float(T[0])))))
        nw = -(-K // L)
        # body-side products from each window's start, all windows at once (identity padded)
        pad = np.zeros((4, nw * L))
        pad[0] = 1.0
        pad[:, :K] = qb
        Gw = _prefix_products(pad.reshape(4, nw, L))
        ir = 1
        for iw, s0 in enumerate(range(0, K, L)):
            e = min(K, s0 + L)
            P = np.empty((4, e - s0 + 1))  # P_k = q_s (x) qb_s (x) ... (x) qb_{k-1}
            P[:, 0] = q
            P[:, 1:] = _qmul(q[:, None], Gw[:, iw, :e - s0])
            S, lons, Q = _solve_window(self, before, start, lon, P, dvb[:, s0:e], T[s0:e],
                                       None if hx is None else hx[s0:e + 1], None if vx is None else vx[s0:e + 1])
            nk = int(np.searchsorted(kept, e, side="right"))
            if nk > ir:
                j = kept[ir:nk] - s0
                rec[0, ir:nk] = S[0, j]
                rec[1, ir:nk] = lons[j]
                rec[2:6, ir:nk] = S[1:, j]
                rec[6:, ir:nk] = Q[:, j]
                ir = nk
            before, start, lon, q = S[:, -2], S[:, -1], float(lons[-1]), Q[:, -1]
            if progress is not None:
                progress(e / K)


def _integrate_loop(sd: Strapdown, before, start, lon, q, qb, dvb, T, hx, vx, kept, rec) -> None:
    """The discrete update of the module docstring, interval by interval, on plain floats
    (for short records, and the reference the windows are tested against).

    ``before``, ``start``: (5,) ``(lat, h, v_e, v_n, v_u)`` at the edge before the first and
    at the first; ``qb`` (4, K), ``dvb`` (3, K): body increments; ``T`` (K,) s; ``kept``:
    the edges to record into the columns 1.. of ``rec`` (10, len(kept)).
    """
    a, e2, a1e2, W, ge, ksom, c1, c2, c3 = sd._constants
    mode = VERTICAL_MODES.index(sd.vertical)
    k1, k2 = sd.k1, sd.k2
    lat_p, h_p, ve_p, vn_p, vu_p = before.tolist()
    lat, h, ve, vn, vu = start.tolist()
    qw, qx, qy, qz = q.tolist()
    hxl = hx.tolist() if hx is not None else None
    vxl = vx.tolist() if vx is not None else None
    keep = None if len(kept) == len(T) + 1 else set(kept.tolist())  # None: every edge
    out = []
    sqrt, sin, cos = math.sqrt, math.sin, math.cos
    for k, dt, aw, ax, ay, az, bx, by, bz in zip(range(len(T)), T.tolist(), *qb.tolist(), *dvb.tolist()):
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
        ze = wen_e * dt
        zn = (wie_n + wen_n) * dt
        zu = (wie_u + wen_u) * dt
        # C_nb(k) dv_b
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
        lat_p, h_p, ve_p, vn_p, vu_p = lat, h, ve, vn, vu
        ve = ve + dve2 - (cn * vum - cu * vnm) * dt
        vn = vn + dvn2 - (cu * vem - ce * vum) * dt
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
            vu = vu + dvu2 - ((ce * vnm - cn * vem) + g) * dt
            h = h + 0.5 * (vu_p + vu) * dt
        elif mode == 1:
            dh = h - hxl[k]
            vu = vu + dvu2 - ((ce * vnm - cn * vem) + g) * dt - k2 * dh * dt
            h = h + (0.5 * (vu_p + vu) - k1 * dh) * dt
        else:
            h = hxl[k + 1]
            vu = vxl[k + 1]
        # horizontal position (trapezoid, radii at mid)
        lat = lat + 0.5 * (vn_p + vn) / rm * dt
        lon = lon + 0.5 * (ve_p + ve) / (rn * cl) * dt
        if keep is None or k + 1 in keep:
            out.append((lat, lon, h, ve, vn, vu, qw, qx, qy, qz))
    rec[:, 1:] = np.array(out).T


def _solve_window(sd: Strapdown, before, start, lon0, P, dvb, T, hx, vx):
    """The discrete update of the module docstring over a window of ``L`` intervals, by
    fixed-point sweeps over the whole window at once.

    Each interval's update is explicit in the two edges before it (mid-interval
    extrapolation), so a sweep ``x <- F(x)`` makes at least one more interval exact, and the
    intervals are weakly coupled (Coriolis, transport rate, gravity gradient: ~1e-4 /s), so
    the sweeps contract by ~1e-3 per sweep over 20 s. They run until one changes no bit (5
    or 6 sweeps at 100 Hz; at most L + 1, by the first argument): that fixed point is the
    same whatever the first guess and wherever the window is cut off, as every sweep is
    made of elementwise operations and prefix sums. The attitude is ``q_k = Qn_k (x) P_k``:
    ``P_k`` the body-side product (given), ``Qn_k`` the product of the navigation-frame
    factors ``(1, -zeta/2)``, swept with the rest; the normalization of the loop is a
    scalar factor, applied at the end. A first guess holds the rates of the first edge.

    Parameters
    ----------
    before, start : (5,) ``(lat_rad, h_m, v_e, v_n, v_u)`` at the edge before the window and at its first edge
    lon0 : float, rad, at the first edge
    P : (4, L + 1) body-side quaternions at the window's edges
    dvb : (3, L) sculling-corrected body increments, m/s; T : (L,) s
    hx, vx : (L + 1,) outside height / vertical speed at the edges, or None

    Returns
    -------
    ``(S (5, L + 1), lon (L + 1,), q (4, L + 1))`` at the window's edges (``S`` rows lat, h,
    v_e, v_n, v_u).
    """
    a, e2, a1e2, W, ge, ksom, c1, c2, c3 = sd._constants
    mode = VERTICAL_MODES.index(sd.vertical)
    L = len(T)
    P = P / np.sqrt(_dot(P, P))  # unit to round-off
    u = _rotate(P[:, :-1], dvb)  # C(P_k) dv_b: in the navigation frame of the window's start
    # state at the edges: column 0 the edge before the window, column 1 its first edge
    S = np.empty((5, L + 2))
    S[:, 0] = before
    S[:, 1:] = start[:, None]
    if mode == 2:
        S[1, 1:] = hx
        S[4, 1:] = vx
    inc = np.empty((5, L + 1))  # first column: the values at the first edge, then the increments
    inc[:, 0] = start
    dQ = np.empty((4, L + 1))
    dQ[:, 0] = (1.0, 0.0, 0.0, 0.0)
    # first guess: the rates, gravity and radii of the first edge held over the window
    lat_s, h_s, ve_s, vn_s, vu_s = start.tolist()
    sl0, cl0 = math.sin(lat_s), math.cos(lat_s)
    w0 = math.sqrt(1.0 - e2 * sl0 * sl0)
    rn0, rm0 = a / w0 + h_s, a1e2 / w0**3 + h_s
    g0 = ge * (1.0 + ksom * sl0 * sl0) / w0 * (1.0 - (c1 - c2 * sl0 * sl0) * h_s + c3 * h_s * h_s)
    win0 = np.array([-vn_s / rm0, W * cl0 + ve_s / rn0, W * sl0 + ve_s * sl0 / (cl0 * rn0)])
    cor0 = win0 + np.array([0.0, W * cl0, W * sl0])
    th = -win0[:, None] * np.concatenate([[0.0], np.cumsum(T)])  # rotation of n since the start
    Qn = np.empty((4, L + 1))
    Qn[1:] = 0.5 * th  # ~ (1 - |th|^2 / 8, th / 2)
    Qn[0] = 1.0 - 0.125 * _dot(th, th)
    thu = _cross(th[:, :-1], u)
    du = u + thu + 0.5 * _cross(th[:, :-1], thu)
    acc0 = -np.cross(cor0, start[2:])
    acc0[2] -= g0
    inc[2:, 1:] = du + acc0[:, None] * T
    V = np.cumsum(inc[2:], axis=1)
    S[0, 2:] = lat_s + np.cumsum(0.5 * (V[1, :-1] + V[1, 1:]) / rm0 * T)
    if mode == 2:
        V[2] = vx
    else:
        S[1, 2:] = h_s + np.cumsum(0.5 * (V[2, :-1] + V[2, 1:]) * T)
    S[2:, 1:] = V
    rn_cl = np.empty(L)  # (N + h) cos(lat) at mid-interval, for the longitude
    k0 = 0  # the intervals before k0 are final: a sweep only changes what comes after its first change
    for _ in range(L + 1):
        Sv, Tv = S[:, k0:], T[k0:]
        M = 1.5 * Sv[:, 1:-1] - 0.5 * Sv[:, :-2]  # mid-interval extrapolation
        latm, hm = M[0], M[1]
        vm = M[2:]
        sl = np.sin(latm)
        cl = np.cos(latm)
        s2 = sl * sl
        w2 = 1.0 - e2 * s2
        w = np.sqrt(w2)
        rn = a / w + hm
        rm = a1e2 / (w2 * w) + hm
        g = ge * (1.0 + ksom * s2) / w * (1.0 - (c1 - c2 * s2) * hm + c3 * hm * hm)
        wie_n = W * cl
        wie_u = W * sl
        wen_n = vm[0] / rn
        w_in = np.array([-vm[1] / rm, wie_n + wen_n, wie_u + wen_n * sl / cl])  # omega_in_n
        zeta = w_in * Tv
        cor = w_in.copy()  # 2 omega_ie_n + omega_en_n
        cor[1] += wie_n
        cor[2] += wie_u
        # navigation-frame rotation: Qn_{k+1} = Qn_k + (0, -zeta_k / 2) (x) Qn_k
        hz = -0.5 * zeta
        qw, qv = Qn[0, k0:-1], Qn[1:, k0:-1]
        dQv = dQ[:, k0:]
        dQv[:, 0] = Qn[:, k0]
        dQv[0, 1:] = -_dot(hz, qv)
        dQv[1:, 1:] = hz * qw + _cross(hz, qv)
        Qn_new = np.cumsum(dQv, axis=1)
        dvn = _rotate(Qn_new[:, :-1], u[:, k0:])  # C(Qn_k / |Qn_k|) u_k
        # (I - [zeta x] / 2) dv_n + (g_n - (2 omega_ie + omega_en) x v) T
        incv = inc[:, k0:]
        incv[:, 0] = Sv[:, 1]
        incv[2:, 1:] = dvn - 0.5 * _cross(zeta, dvn) - _cross(cor, vm) * Tv
        incv[4, 1:] -= g * Tv
        if mode == 1:
            dh = Sv[1, 1:-1] - hx[k0:-1]
            incv[4, 1:] -= sd.k2 * dh * Tv
        S_new = np.empty((5, L + 1 - k0))  # edges k0..L
        V = np.cumsum(incv[2:], axis=1, out=S_new[2:])
        if mode == 2:
            V[2] = vx[k0:]
            S_new[1] = hx[k0:]
        else:
            dz = 0.5 * (V[2, :-1] + V[2, 1:])
            incv[1, 1:] = (dz - sd.k1 * dh) * Tv if mode == 1 else dz * Tv
            np.cumsum(incv[1], out=S_new[1])
        incv[0, 1:] = 0.5 * (V[1, :-1] + V[1, 1:]) / rm * Tv
        np.cumsum(incv[0], out=S_new[0])
        rn_cl[k0:] = rn * cl
        changed_s = np.flatnonzero((S_new != Sv[:, 1:]).any(axis=0))
        changed_q = np.flatnonzero((Qn_new != Qn[:, k0:]).any(axis=0))
        Sv[:, 1:] = S_new
        Qn[:, k0:] = Qn_new
        if not (changed_s.size or changed_q.size):
            break
        k0 += int(min(changed_s[0] if changed_s.size else L, changed_q[0] if changed_q.size else L))
    dlon = np.empty(L + 1)
    dlon[0] = lon0
    dlon[1:] = 0.5 * (S[2, 1:-1] + S[2, 2:]) / rn_cl * T
    Q = _qmul(Qn, P)
    Q /= np.sqrt(_dot(Q, Q))
    return S[:, 1:], np.cumsum(dlon), Q


def segment_carry(sol: NavSolution, dtheta_rad, dv_mps):
    """``(prev_increments, prev_state)`` to continue after ``sol`` (recorded at every edge) with
    :meth:`Strapdown.run`: the last increments (3,), (3,) of the segment and the state
    ``(lat_rad, h_m, v_e, v_n, v_u)`` at its second-last edge."""
    if len(sol) < 2:
        raise ValidationError("sol", "a segment of at least one interval recorded at every edge", len(sol))
    i = len(sol) - 2
    return ((np.asarray(dtheta_rad[-1], float), np.asarray(dv_mps[-1], float)),
            (float(sol.lat_rad[i]), float(sol.h_m[i]), *(float(x) for x in sol.v_n_mps[i])))
