"""Camera geometry: projection, N-view triangulation, ray / height-map intersection, resection.

All functions work in one Cartesian "world" frame ``w`` of the caller's choice (ECEF, or
a local ENU frame, in metres); a camera is its position ``cam_pos_w`` (3,) m and its
attitude ``C_wc`` (3, 3) (camera axes, OpenCV x right / y down / z optical axis, to
world). With the 3x3 intrinsic matrix ``K`` a world point ``X`` projects to::

    x_c = C_wc^T (X - cam_pos_w),      [u, v, 1]^T ~ K x_c

(the seed's collinearity equations 43-48, without their index typos).

Triangulation (seed eq 46 for two frames, generalised): the point closest in the least
squares sense to the N viewing rays, refined by Gauss-Newton on the reprojection errors;
its covariance is ``sigma_px^2 (J^T J)^-1`` with ``J`` the (2N, 3) Jacobian of the
projections, so the error predicted from the pixel noise and the baseline is part of the
answer. Resection (seed eq 49-50): OpenCV's PnP with RANSAC, refined by Levenberg-
Marquardt, with covariance ``sigma_px^2 (J^T J)^-1`` of ``(phi_w, cam_pos_w)`` where the
attitude error is the small rotation ``C_wc_true = (I + [phi_w x]) C_wc``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from oins.errors import ValidationError
from oins.rotations import skew


def _check_K(K) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValidationError("K", "a 3x3 intrinsic matrix", K.shape)
    return K


def project(points_w: np.ndarray, cam_pos_w: np.ndarray, C_wc: np.ndarray, K: np.ndarray):
    """Pinhole projection of (N, 3) world points, m: ``(uv (N, 2) px, depth (N,) m along z_c)``."""
    K = _check_K(K)
    X = np.asarray(points_w, float).reshape(-1, 3)
    xc = (X - np.asarray(cam_pos_w, float)) @ np.asarray(C_wc, float)  # rows: C_wc^T (X - p)
    z = xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * xc[:, 0] / z + K[0, 1] * xc[:, 1] / z + K[0, 2]
        v = K[1, 1] * xc[:, 1] / z + K[1, 2]
    return np.column_stack([u, v]), z


def rays_camera(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Unit viewing rays (N, 3) in the camera frame of pixels ``uv`` (N, 2) (no distortion)."""
    K = _check_K(K)
    uv = np.asarray(uv, float).reshape(-1, 2)
    h = np.column_stack([uv, np.ones(len(uv))])
    d = np.linalg.solve(K, h.T).T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _projection_jacobian(X: np.ndarray, cam_pos_w: np.ndarray, C_wc: np.ndarray, K: np.ndarray) -> np.ndarray:
    """d(uv)/dX (P, 2, 3) of world points X (P, 3) for one camera."""
    xc = (X - cam_pos_w) @ C_wc
    x, y, z = xc[:, 0], xc[:, 1], xc[:, 2]
    # d(u,v)/d(x_c): [[fx/z, s/z, -(fx x + s y)/z^2], [0, fy/z, -fy y/z^2]]
    fx, s, fy = K[0, 0], K[0, 1], K[1, 1]
    J = np.zeros((len(X), 2, 3))
    J[:, 0, 0] = fx / z
    J[:, 0, 1] = s / z
    J[:, 0, 2] = -(fx * x + s * y) / z**2
    J[:, 1, 1] = fy / z
    J[:, 1, 2] = -fy * y / z**2
    return J @ C_wc.T  # chain rule: x_c = C_wc^T (X - p)


@dataclass
class Triangulation:
    """Triangulated points.

    Attributes
    ----------
    points_w : (P, 3) m.
    cov_w : (P, 3, 3) m^2, predicted covariance from ``sigma_px`` and the geometry.
    residual_px : (P, V, 2) reprojection residuals (measured - projected).
    ok : (P,) bool, in front of every camera and well conditioned.
    """

    points_w: np.ndarray
    cov_w: np.ndarray
    residual_px: np.ndarray
    ok: np.ndarray


def triangulate(uv: np.ndarray, cam_pos_w: np.ndarray, C_wc: np.ndarray, K: np.ndarray,
                sigma_px: float = 1.0, iterations: int = 5) -> Triangulation:
    """Points seen in V >= 2 views.

    Parameters
    ----------
    uv : (P, V, 2) px, point p in view v (or (V, 2) for one point).
    cam_pos_w : (V, 3) m camera positions.
    C_wc : (V, 3, 3) camera-to-world DCMs.
    K : (3, 3) intrinsics (same camera in every view).
    sigma_px : pixel noise (1 sigma, each axis) for the predicted covariance.
    iterations : Gauss-Newton iterations after the linear (ray least-squares) solution.
    """
    K = _check_K(K)
    uv = np.asarray(uv, float)
    single = uv.ndim == 2
    if single:
        uv = uv[None]
    P, V = uv.shape[:2]
    cam_pos_w = np.asarray(cam_pos_w, float).reshape(V, 3)
    C_wc = np.asarray(C_wc, float).reshape(V, 3, 3)
    if V < 2:
        raise ValidationError("uv", "at least 2 views per point", V)
    # Linear: minimise sum_v |(I - d d^T)(X - p_v)|^2 over the rays d_v (world frame).
    origin = cam_pos_w.mean(axis=0)  # work relative to the cameras: ECEF coordinates are large
    pos = cam_pos_w - origin
    A = np.zeros((P, 3, 3))
    b = np.zeros((P, 3))
    for v in range(V):
        d = rays_camera(uv[:, v], K) @ C_wc[v].T  # (P, 3) world rays
        Pm = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        A += Pm
        b += Pm @ pos[v]
    cond_ok = np.linalg.cond(A) < 1e12
    A[~cond_ok] = np.eye(3)
    X = np.linalg.solve(A, b[..., None])[..., 0]
    # Gauss-Newton on reprojection error.
    for _ in range(iterations):
        JtJ = np.zeros((P, 3, 3))
        Jtr = np.zeros((P, 3))
        for v in range(V):
            pred, _ = project(X, pos[v], C_wc[v], K)
            r = uv[:, v] - pred
            J = _projection_jacobian(X, pos[v], C_wc[v], K)
            JtJ += np.transpose(J, (0, 2, 1)) @ J
            Jtr += np.einsum("pji,pj->pi", J, r)
        good = np.linalg.cond(JtJ) < 1e15
        JtJ[~good] = np.eye(3)
        X = X + np.where(good[:, None], np.linalg.solve(JtJ, Jtr[..., None])[..., 0], 0.0)
    JtJ = np.zeros((P, 3, 3))
    res = np.zeros((P, V, 2))
    front = np.ones(P, bool)
    for v in range(V):
        pred, z = project(X, pos[v], C_wc[v], K)
        res[:, v] = uv[:, v] - pred
        front &= z > 0
        J = _projection_jacobian(X, pos[v], C_wc[v], K)
        JtJ += np.transpose(J, (0, 2, 1)) @ J
    good = cond_ok & front & (np.linalg.cond(JtJ) < 1e15)
    JtJ[~good] = np.eye(3)
    cov = sigma_px**2 * np.linalg.inv(JtJ)
    cov[~good] = np.nan
    out = Triangulation(points_w=X + origin, cov_w=cov, residual_px=res, ok=good)
    if single:
        out = Triangulation(out.points_w[0], out.cov_w[0], out.residual_px[0], out.ok[0])
    return out


def intersect_height_map(origin_n: np.ndarray, rays_n: np.ndarray,
                         height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
                         h_min_m: float, h_max_m: float, n_steps: int = 64, tol_m: float = 1e-3,
                         max_iter: int = 60):
    """First intersection of rays with a height map ``z = height_fn(x, y)`` in a local level frame.

    Parameters
    ----------
    origin_n : (3,) m ray origin (camera position) in a local level frame (x, y horizontal, z up).
    rays_n : (N, 3) ray directions in that frame (need not be unit).
    height_fn : vectorised ``h(x (M,), y (M,)) -> (M,)`` m, the surface height.
    h_min_m, h_max_m : bounds of the surface height over the area.
    n_steps : marching steps between the two bounds (finds the first crossing, so a ridge in
        front of a valley is hit, as the camera sees it).

    Returns
    -------
    points_n : (N, 3) m (NaN where missed); hit : (N,) bool.
    """
    o = np.asarray(origin_n, float).reshape(3)
    d = np.asarray(rays_n, float).reshape(-1, 3)
    n = len(d)
    pts = np.full((n, 3), np.nan)
    down = d[:, 2] < -1e-12
    hit = np.zeros(n, bool)
    if not down.any():
        return pts, hit
    dd = d[down]
    s_top = np.maximum((h_max_m - o[2]) / dd[:, 2], 0.0)
    s_bot = (h_min_m - o[2]) / dd[:, 2]
    valid = s_bot > 0

    def g(s):
        q = o + s[:, None] * dd
        return q[:, 2] - height_fn(q[:, 0], q[:, 1])

    lo = s_top.copy()
    hi = np.full(len(dd), np.nan)
    g_prev = g(lo)
    found = g_prev <= 0  # origin already below the surface bound
    hi[found] = lo[found]
    for k in range(1, n_steps + 1):
        s = s_top + (s_bot - s_top) * k / n_steps
        gs = g(s)
        new = (~found) & (gs <= 0)
        hi[new] = s[new]
        lo = np.where(found | new, lo, s)
        found |= new
    # bisection then secant-free refinement on [lo, hi]
    ok = found & valid
    a = lo[ok]
    b = hi[ok]
    sub = dd[ok]

    def gsub(s):
        q = o + s[:, None] * sub
        return q[:, 2] - height_fn(q[:, 0], q[:, 1])

    for _ in range(max_iter):
        m = 0.5 * (a + b)
        gm = gsub(m)
        above = gm > 0
        a = np.where(above, m, a)
        b = np.where(above, b, m)
        if np.max(np.abs(b - a) * np.linalg.norm(sub, axis=1), initial=0.0) < tol_m:
            break
    s = 0.5 * (a + b)
    idx = np.nonzero(down)[0][ok]
    pts[idx] = o + s[:, None] * sub
    hit[idx] = True
    return pts, hit


@dataclass
class Resection:
    """Camera pose from known points.

    Attributes
    ----------
    cam_pos_w : (3,) m; C_wc : (3, 3) camera-to-world.
    cov : (6, 6) covariance of ``(phi_w (rad), cam_pos_w (m))``, ``C_true = (I + [phi x]) C_wc``.
    inliers : (N,) bool, the points RANSAC kept.
    residual_px : (N, 2) reprojection residuals.
    """

    cam_pos_w: np.ndarray
    C_wc: np.ndarray
    cov: np.ndarray
    inliers: np.ndarray
    residual_px: np.ndarray


def _pose_jacobian(X: np.ndarray, cam_pos: np.ndarray, C_wc: np.ndarray, K: np.ndarray) -> np.ndarray:
    """d(uv)/d(phi_w, cam_pos_w), (N, 2, 6)."""
    Jx = _projection_jacobian(X, cam_pos, C_wc, K)  # d uv / d X  (N,2,3)
    # x_c = C_wc^T (I - [phi x]) (X - p) to first order = C^T (X - p) + C^T [(X - p) x] phi
    # so d uv / d phi = J_c C^T [(X - p) x] = Jx [(X - p) x];  d uv / d p = -Jx
    dphi = Jx @ skew(X - cam_pos)
    return np.concatenate([dphi, -Jx], axis=2)


def resect(points_w: np.ndarray, uv: np.ndarray, K: np.ndarray, dist_coeffs: np.ndarray | None = None,
           sigma_px: float = 1.0, ransac: bool = True, reprojection_px: float = 3.0,
           confidence: float = 0.999, iterations: int = 200) -> Resection:
    """Camera pose from N >= 3 world points and their pixels (OpenCV PnP + RANSAC + LM).

    Parameters
    ----------
    points_w : (N, 3) m known points; uv : (N, 2) px their pixels; K : (3, 3).
    dist_coeffs : OpenCV distortion coefficients (None = none).
    sigma_px : pixel noise (1 sigma per axis) for the covariance.
    ransac : reject outliers by RANSAC (needs N >= 4; with 3 points SQPnP is used directly).
    """
    K = _check_K(K)
    X = np.asarray(points_w, float).reshape(-1, 3)
    uv = np.asarray(uv, float).reshape(-1, 2)
    n = len(X)
    if n < 3 or len(uv) != n:
        raise ValidationError("points_w/uv", "N >= 3 points with N pixels", (n, len(uv)))
    dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, float)
    origin = X.mean(axis=0)
    Xl = X - origin
    inl = np.ones(n, bool)
    if ransac and n >= 4:
        ok, rvec, tvec, idx = cv2.solvePnPRansac(Xl, uv, K, dist, iterationsCount=iterations,
                                                 reprojectionError=reprojection_px, confidence=confidence,
                                                 flags=cv2.SOLVEPNP_SQPNP)
        if not ok or idx is None or len(idx) < 3:
            raise ValidationError("resect", "a pose consistent with the points", "RANSAC found none")
        inl = np.zeros(n, bool)
        inl[idx.ravel()] = True
    else:
        ok, rvec, tvec = cv2.solvePnP(Xl, uv, K, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            raise ValidationError("resect", "a pose consistent with the points", "PnP failed")
    if inl.sum() >= 4:
        rvec, tvec = cv2.solvePnPRefineLM(Xl[inl], uv[inl], K, dist, rvec, tvec)
    R_cw = cv2.Rodrigues(rvec)[0]
    C_wc = R_cw.T
    cam_l = -C_wc @ tvec.ravel()
    if dist_coeffs is None or not np.any(dist):
        pred, _ = project(Xl, cam_l, C_wc, K)
    else:
        pred = cv2.projectPoints(Xl, rvec, tvec, K, dist)[0].reshape(-1, 2)
    res = uv - pred
    J = _pose_jacobian(Xl[inl], cam_l, C_wc, K).reshape(-1, 6)
    JtJ = J.T @ J
    cov = sigma_px**2 * np.linalg.pinv(JtJ)
    return Resection(cam_pos_w=cam_l + origin, C_wc=C_wc, cov=cov, inliers=inl, residual_px=res)
