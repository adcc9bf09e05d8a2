"""Camera (pixel) rows of the filter: the thesis's reference points (sections 2.3, 3.3, eq 28-32).

A reference point ("landmark") is a terrain point the front end tracks across frames. Its
pixel is predicted from the filter's nominal state:

``p_c = C_ce_hat (X_L_hat - r_c_hat)``, ``r_c = r_e + C_en C_nb l_b``,
``C_ce_hat = (C_bc Rot(theta_hat))^T C_nb_hat^T C_ne``,
``(x, y) = p_c[:2] / p_c[2]``, distorted by the nominal lens model (OpenCV k1, k2, p1, p2,
k3), ``u = (f + df_hat) x_d + cx + dcx_hat``, ``v = (f + df_hat) y_d + cy + dcy_hat``.

Rows are *predicted minus measured* pixels (u, v per landmark), so ``residual = H dx + v``
with the error state *computed minus true* of :mod:`oins.fusion.measurements`. With
``J = d(u, v) / d p_c`` (projection and distortion), ``C_cn = C_cb C_bn``,
``g = C_ne (X_L - r_e)`` (the landmark from the INS, ENU):

* position (E, N, U): ``J C_cn ([g x] A - I)``; ``A`` maps the position error to the
  rotation of the local frame it implies (``[-dN/(M+h), dE/(N+h), dE tan(L)/(N+h)]``);
* attitude: ``-J C_cn [g x]`` (for ``C_nb_hat = (I - [phi x]) C_nb``; lever arm included);
* landmark (ECEF): ``J C_ce``;
* calibration: ``(x_d, 1, 0; y_d, 0, 1)`` on (df, dcx, dcy), ``J [p_c x]`` on the boresight.

Each H is checked against finite differences of :meth:`CameraRows.predict` in the tests.

Why landmarks as states (EKF-SLAM with a bounded active set) and not MSCKF: at 4000 m a
point stays in the 64-deg field of view for 2-3 minutes at 110 km/h, i.e. 300+ frames at
2 Hz, so a handful of long-lived points carry the information; MSCKF would need a window of
pose clones as long as a track (hundreds of clones, each 6+ states) to use it, and a short
window (1-10 s baseline at 4000 m range) resolves depth only to hundreds of metres. A
landmark is initialized at its first use from the filter's pose, its pixel and the onboard
height map (the thesis's map option, eq 45-46) with its full cross-covariance to the other
states (:func:`initialize_landmark`): ``P_LL = G_x P G_x^T + M^-1 diag(s_px^2, s_px^2, s_h^2) M^-T``,
``P_Lx = G_x P``. So its error is correlated with the INS error at assignment (eq 28): the
filter never believes it sees absolute position from a point it placed itself. Absolute
information comes only from GNSS and from the map's heights. The baseline mode treating
points as known (``camera_landmarks = "known"``) skips the cross-covariance and is labelled
as such: it is inconsistent by construction.
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth
from oins.errors import ValidationError
from oins.fusion import error_model as em
from oins.fusion.measurements import Nominal

IPOS = np.array([em.IE, em.IN, em.IH])


def skew_batch(v) -> np.ndarray:
    """Cross-product matrices (N, 3, 3) of vectors (N, 3): ``skew_batch(v)[i] @ w = v[i] x w``."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


class NominalCamera:
    """The estimator's camera: nominal (datasheet) intrinsics, distortion and mount.

    K : (3, 3) px (square pixels, no skew); dist_coeffs : (5,) OpenCV order; C_bc : (3, 3)
    camera to body; lever_arm_b_m : (3,) camera centre from the body origin, body axes, m;
    width_px, height_px : image size. ``from_camera`` takes any object with these attributes
    (e.g. :class:`oins.render.camera.PinholeCamera` built from the nominal ``[camera]`` values).
    """

    def __init__(self, K, dist_coeffs, C_bc, lever_arm_b_m, width_px: int, height_px: int):
        self.K = np.asarray(K, float).reshape(3, 3)
        self.dist = np.zeros(5)
        d = np.asarray(dist_coeffs, float).ravel()
        self.dist[:d.size] = d
        self.C_bc = np.asarray(C_bc, float).reshape(3, 3)
        self.lever_b_m = np.asarray(lever_arm_b_m, float).reshape(3)
        self.width_px = int(width_px)
        self.height_px = int(height_px)

    @classmethod
    def from_camera(cls, cam) -> "NominalCamera":
        return cls(cam.K, cam.dist_coeffs, cam.C_bc, cam.lever_arm_b_m, cam.width_px, cam.height_px)

    # -- lens ---------------------------------------------------------------------------------
    def distort(self, x, y):
        """Normalized (x, y) arrays to distorted ones, and the Jacobian (..., 2, 2)."""
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d rad / d r2
        xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        D = np.empty(np.shape(x) + (2, 2))
        D[..., 0, 0] = rad + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
        D[..., 0, 1] = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
        D[..., 1, 0] = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
        D[..., 1, 1] = rad + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
        return xd, yd, D

    def undistort(self, xd, yd, iterations: int = 20):
        """Inverse of :meth:`distort` by fixed-point iteration (normalized coordinates)."""
        x, y = np.array(xd, float), np.array(yd, float)
        if not np.any(self.dist):
            return x, y
        k1, k2, p1, p2, k3 = self.dist
        for _ in range(iterations):
            r2 = x * x + y * y
            rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            x = (xd - 2.0 * p1 * x * y - p2 * (r2 + 2.0 * x * x)) / rad
            y = (yd - p1 * (r2 + 2.0 * y * y) - 2.0 * p2 * x * y) / rad
        return x, y

    def intrinsics(self, nom: Nominal):
        """(f, cx, cy) px: the nominal ones plus the filter's calibration estimate."""
        f, cx, cy = self.K[0, 0], self.K[0, 2], self.K[1, 2]
        if nom.cam_intr_px is not None:
            df, dcx, dcy = nom.cam_intr_px
            return f + df, cx + dcx, cy + dcy
        return f, cx, cy

    def C_bc_est(self, nom: Nominal) -> np.ndarray:
        return self.C_bc if nom.cam_R is None else self.C_bc @ nom.cam_R

    # -- pose ---------------------------------------------------------------------------------
    def pose(self, nom: Nominal):
        """Estimated camera pose: (centre (3,) ECEF m, C_ec (3, 3)), kept in ``nom``'s cache."""
        cam, pose = nom._cache.get("camera_pose", (None, None))
        if cam is not self:
            r_e, _, C_en = nom.ecef()
            C_nb = nom.nav.C_nb
            pose = r_e + C_en @ (C_nb @ self.lever_b_m), C_en @ C_nb @ self.C_bc_est(nom)
            nom._cache["camera_pose"] = (self, pose)
        return pose

    def pixel_rays_e(self, nom: Nominal, uv) -> np.ndarray:
        """ECEF unit directions (N, 3) through pixels ``uv`` (N, 2) from the estimated pose."""
        f, cx, cy = self.intrinsics(nom)
        uv = np.atleast_2d(np.asarray(uv, float))
        x, y = self.undistort((uv[:, 0] - cx) / f, (uv[:, 1] - cy) / f)
        d = np.column_stack([x, y, np.ones(len(x))]) @ self.pose(nom)[1].T
        return d / np.linalg.norm(d, axis=1)[:, None]

    def project_points(self, nom: Nominal, X_e_m):
        """Pixels (N, 2) of ECEF points (N, 3) from the estimated pose, and their depth z_c (N,)."""
        r_c, C_ec = self.pose(nom)
        p = (np.atleast_2d(X_e_m) - r_c) @ C_ec
        f, cx, cy = self.intrinsics(nom)
        with np.errstate(divide="ignore", invalid="ignore"):
            xd, yd, _ = self.distort(p[:, 0] / p[:, 2], p[:, 1] / p[:, 2])
        uv = np.column_stack([f * xd + cx, f * yd + cy])
        uv[p[:, 2] <= 0] = np.nan
        return uv, p[:, 2]


def _frame_rotation_matrix(nom: Nominal) -> np.ndarray:
    """A (3, 3): rotation of the local ENU frame (rad, ENU axes) per metre of (E, N, U) position error."""
    n = nom.nav
    m_m, n_m = earth.radii_of_curvature(n.lat_rad, nom.ellipsoid)
    A = np.zeros((3, 3))
    A[0, 1] = -1.0 / (m_m + n.h_m)
    A[1, 0] = 1.0 / (n_m + n.h_m)
    A[2, 0] = math.tan(n.lat_rad) / (n_m + n.h_m)
    return A


class CameraRows:
    """Pixel rows of one frame: landmarks ``slots`` (m,) measured at ``uv_px`` (m, 2).

    Calling it on a :class:`Nominal` (with ``landmark_e_m``) returns ``(residual (2m,), H (2m,
    n_states), R (2m, 2m))``, rows ordered (u0, v0, u1, v1, ...). ``known_e_m`` (m, 3): the
    labelled "known points" baseline, the points are given and have no states.
    """

    kind = "cam"

    def __init__(self, camera: NominalCamera, slots, uv_px, sigma_px: float, known_e_m=None):
        self.camera = camera
        self.slots = np.asarray(slots, int).reshape(-1)
        self.uv = np.asarray(uv_px, float).reshape(-1, 2)
        if len(self.uv) != len(self.slots):
            raise ValidationError("camera rows", f"{len(self.slots)} pixels", len(self.uv))
        self.z = self.uv.reshape(-1)
        self.R = np.eye(len(self.z)) * float(sigma_px) ** 2
        self.known = None if known_e_m is None else np.asarray(known_e_m, float).reshape(-1, 3)

    def points(self, nom: Nominal) -> np.ndarray:
        return self.known if self.known is not None else nom.landmark_e_m[self.slots]

    def predict(self, nom: Nominal) -> np.ndarray:
        return self.camera.project_points(nom, self.points(nom))[0].reshape(-1)

    def jacobians(self, nom: Nominal):
        """(predicted uv (m, 2), H_pos (m, 2, 3), H_phi (m, 2, 3), H_cal (m, 2, 6), H_lm (m, 2, 3))."""
        cam = self.camera
        X = self.points(nom)
        r_e, _, C_en = nom.ecef()
        C_nb = nom.nav.C_nb
        C_cn = (C_nb @ cam.C_bc_est(nom)).T
        g = (X - r_e) @ C_en  # ENU, from the body origin
        w = g - C_nb @ cam.lever_b_m
        p = w @ C_cn.T
        z = p[:, 2]
        x, y = p[:, 0] / z, p[:, 1] / z
        xd, yd, D = cam.distort(x, y)
        f, cx, cy = cam.intrinsics(nom)
        dproj = np.zeros((len(z), 2, 3))
        dproj[:, 0, 0] = dproj[:, 1, 1] = 1.0 / z
        dproj[:, 0, 2] = -x / z
        dproj[:, 1, 2] = -y / z
        J = f * D @ dproj  # (m, 2, 3) d uv / d p_c
        JC = J @ C_cn
        A = _frame_rotation_matrix(nom)
        G = skew_batch(g)
        H_pos = JC @ (G @ A - np.eye(3))
        H_phi = -JC @ G
        H_lm = JC @ C_en.T
        H_cal = np.zeros((len(z), 2, 6))
        H_cal[:, 0, 0], H_cal[:, 1, 0] = xd, yd
        H_cal[:, 0, 1] = H_cal[:, 1, 2] = 1.0
        H_cal[:, :, 3:] = J @ skew_batch(p)
        uv = np.column_stack([f * xd + cx, f * yd + cy])
        return uv, H_pos, H_phi, H_cal, H_lm

    def __call__(self, nom: Nominal):
        uv, H_pos, H_phi, H_cal, H_lm = self.jacobians(nom)
        m = len(self.slots)
        H = np.zeros((2 * m, nom.n_states))
        H[:, IPOS] = H_pos.reshape(2 * m, 3)
        H[:, em.IPHI] = H_phi.reshape(2 * m, 3)
        if nom.n_calib:
            H[:, nom.block("calib")] = H_cal.reshape(2 * m, 6)
        if self.known is None:
            cols = nom.landmark_cols(self.slots)
            rows = np.arange(2 * m).reshape(m, 2)
            H[rows[:, :, None], cols[:, None, :]] = H_lm
        return uv.reshape(-1) - self.z, H, self.R


def intersect_map(camera: NominalCamera, nom: Nominal, uv, height_map, iterations: int = 12, tol_m: float = 0.05):
    """Points (N, 3) ECEF where the rays of pixels ``uv`` (N, 2) from the estimated pose meet
    the onboard height map (``height_map.height_m(lat_rad, lon_rad)``), and a converged flag (N,).

    Root of ``dh(s)`` = the ray's height above the map at range ``s``: the first step assumes
    flat ground (``d dh / ds = -cos(incidence)``), later ones are secant steps on the last two
    ranges (superlinear: about 4 steps to 0.1 mm where the flat-ground fixed point took 12 on
    the demo's slopes), falling back to the flat-ground step where the secant is undefined or
    says the ray climbs.
    """
    r_c, _ = camera.pose(nom)
    d = camera.pixel_rays_e(nom, uv)
    ell = nom.ellipsoid
    lat0, lon0, h0 = nom.nav.lat_rad, nom.nav.lon_rad, nom.nav.h_m
    up = earth.C_en(lat0, lon0)[:, 2]
    cos_inc = -(d @ up)
    ok = cos_inc > 0.05
    flat = np.where(ok, cos_inc, 1.0)
    h_ground = float(height_map.height_m(np.array([lat0]), np.array([lon0]))[0])
    s = np.where(ok, (h0 - h_ground) / flat, np.nan)
    done = np.zeros(len(d), bool)
    s_prev = dh_prev = None
    for _ in range(iterations):
        P = r_c + s[:, None] * d
        lat, lon, h = earth.ecef_to_geodetic(P[:, 0], P[:, 1], P[:, 2], ell)
        dh = np.asarray(h) - height_map.height_m(lat, lon)
        done = ok & (np.abs(dh) < tol_m)
        if np.all(done | ~ok):
            break
        rate = -flat  # d dh / ds over flat ground
        if s_prev is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                sec = (dh - dh_prev) / (s - s_prev)
            use = np.isfinite(sec) & (sec < -0.05 * flat) & (np.abs(s - s_prev) > 1e-9)
            rate = np.where(use, sec, rate)
        s_prev, dh_prev = s, dh
        s = s - dh / rate
    P = r_c + s[:, None] * d
    return P, done & np.isfinite(s) & (s > 0)


def map_linearization_var_m2(height_m, X_e_m, slope, P_enu_h_m2, ellipsoid) -> float:
    """Mean square (m^2) of the map's departure from its tangent plane at ``X_e_m`` (3,) ECEF
    over the landmark's horizontal uncertainty ``P_enu_h_m2`` (2, 2) (E, N).

    ``height_m(lat_rad (K,), lon_rad (K,)) -> (K,)`` is the onboard map, ``slope`` its
    (dh/dE, dh/dN) at the point. The unscented transform of the departure ``d`` (2 dimensions,
    kappa = 1): the map at +-sqrt(3) sigma along the two principal axes of ``P_enu_h_m2``,
    ``E[d^2] = sum(d_k^2) / 6``; exact for a quadratic surface (``k x^2 / 2``:
    ``3 k^2 s^4 / 4``) and for a kink through the point (slope change ``D``: ``D^2 s^2 / 2``).
    Zero on a plane; on steep, broken relief the plane a landmark is started on can be metres
    off the ground it actually lies on (a kink of the map a few metres away).
    """
    w, V = np.linalg.eigh(0.5 * (P_enu_h_m2 + P_enu_h_m2.T))
    axes = V * np.sqrt(3.0 * np.maximum(w, 0.0))
    offsets = np.concatenate([axes, -axes], axis=1).T  # (4, 2) E, N m
    lat, lon, h = earth.ecef_to_geodetic(*X_e_m, ellipsoid)
    m_m, n_m = earth.radii_of_curvature(lat, ellipsoid)
    lat_k = lat + offsets[:, 1] / (m_m + h)
    lon_k = lon + offsets[:, 0] / ((n_m + h) * math.cos(lat))
    h_k = np.asarray(height_m(np.append(lat_k, lat), np.append(lon_k, lon)), float)
    dev = h_k[:4] - h_k[4] - offsets @ np.asarray(slope, float)
    return float(np.sum(dev**2)) / 6.0


def initialize_landmark(P_full: np.ndarray, nom: Nominal, camera: NominalCamera, slot: int, uv, act: np.ndarray,
                        map_slope, sigma_px: float, sigma_h_m: float, map_height_m=None, map_terms=None) -> np.ndarray:
    """Covariance of a new landmark in ``slot`` (its position already in ``nom.landmark_e_m``),
    written into ``P_full`` in place over the active indices ``act`` (which must include the slot).

    The landmark lies on the ray of pixel ``uv`` (2,) and on the map surface of local slope
    ``map_slope`` = (dh/dE, dh/dN): ``M dL = [-H_x dx + e_px; e_h]`` with ``M = [H_L; c^T]``,
    ``c = C_ne^T [-s_E, -s_N, 1]``, so ``G_x = -M^-1 [H_x; 0]``. With the map-error field's
    nodes (``map_terms`` = (state columns (4,), weights (4,)) of the point's cell, the landmark's
    position on the map corrected by the field: :class:`oins.fusion.map_field.CorrectedMap`) the
    height row is ``-sum w_k d_k + e_h``: ``G`` on node ``k`` is ``-w_k M^-1[:, 2]``, and ``e_h``
    keeps only the point's own map error. With ``map_height_m`` (the
    onboard map's ``height_m``) the height error ``e_h`` also holds the map's departure from
    that plane over the landmark's horizontal uncertainty (:func:`map_linearization_var_m2`,
    from a first pass with ``sigma_h_m`` alone): the tangent plane is the map only near the
    point, and the point seen lies metres away when the pose is metres off.
    """
    rows = CameraRows(camera, [slot], np.reshape(uv, (1, 2)), sigma_px)
    _, H, _ = rows(nom)
    cols = nom.landmark_cols([slot])[0]
    H_L = H[:, cols]
    H_x = H.copy()
    H_x[:, cols] = 0.0
    lat, lon, _ = earth.ecef_to_geodetic(*nom.landmark_e_m[slot], nom.ellipsoid)
    c = earth.C_en(lat, lon) @ np.array([-map_slope[0], -map_slope[1], 1.0])
    M = np.vstack([H_L, c])
    Minv = np.linalg.inv(M)
    others = act[~np.isin(act, cols)]
    G_x = -Minv[:, :2] @ H_x[:, others]  # (3, n_others)
    if map_terms is not None:  # the map's error field: the landmark sits on the map minus it
        for col, w in zip(*map_terms):
            G_x[:, others == int(col)] -= float(w) * Minv[:, 2:3]
    P_oo = P_full[np.ix_(others, others)]
    P_Lx = G_x @ P_oo
    P_pose = G_x @ P_oo @ G_x.T
    var_h = sigma_h_m**2
    P_LL = P_pose + Minv @ np.diag([sigma_px**2, sigma_px**2, var_h]) @ Minv.T
    if map_height_m is not None:
        C = earth.C_en(lat, lon)
        var_h += map_linearization_var_m2(map_height_m, nom.landmark_e_m[slot], map_slope,
                                          (C.T @ P_LL @ C)[:2, :2], nom.ellipsoid)
        P_LL = P_pose + Minv @ np.diag([sigma_px**2, sigma_px**2, var_h]) @ Minv.T
    P_full[cols, :] = 0.0
    P_full[:, cols] = 0.0
    P_full[np.ix_(cols, others)] = P_Lx
    P_full[np.ix_(others, cols)] = P_Lx.T
    P_full[np.ix_(cols, cols)] = 0.5 * (P_LL + P_LL.T)
    return P_full


__all__ = ["NominalCamera", "CameraRows", "intersect_map", "initialize_landmark",
           "map_linearization_var_m2"]
