"""Pinhole camera model (OpenCV conventions) with optional radial/tangential distortion.

Frames and pixels
    Camera frame ``c`` = OpenCV: x right, y down, z along the optical axis. Pixel
    coordinates ``(u, v)``: u to the right (column), v downwards (row); the centre of
    pixel (row r, column c) is at ``(u, v) = (c, r)``, so the image spans
    ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` (OpenCV's convention).
Field of view
    Square pixels (fx = fy). The HORIZONTAL field of view is kept: the full image width
    ``W`` spans ``hfov``, ``fx = (W / 2) / tan(hfov / 2)``; the vertical one follows from the
    aspect ratio. The seed's 64 x 48 deg is 4:3: at 640 x 480 the vertical FOV is 50.0 deg,
    at the seed's 1920 x 1280 (3:2) it is 45.2 deg. At 4000 m, nadir, the swath is
    ``2 * 4000 * tan(32 deg) = 4998.8 m``.
Mount
    ``C_bc`` maps camera axes to body axes (default :data:`oins.rotations.C_BC_NADIR`);
    ``lever_arm_b_m`` is the camera centre relative to the body (INS) origin, body axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from oins.errors import ValidationError
from oins.rotations import C_BC_NADIR


def sample_bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples (N,) of a (H, W) image (e.g. a depth map) at (N, 2) pixel coordinates,
    pixel centres at integers (the convention above); NaN outside the image."""
    h, w = img.shape
    u, v = uv[:, 0], uv[:, 1]
    ok = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    out = np.full(len(uv), np.nan)
    u0 = np.clip(np.floor(u[ok]).astype(int), 0, w - 2)
    v0 = np.clip(np.floor(v[ok]).astype(int), 0, h - 2)
    a = u[ok] - u0
    b = v[ok] - v0
    d = img.astype(np.float64)
    out[ok] = ((1 - a) * (1 - b) * d[v0, u0] + a * (1 - b) * d[v0, u0 + 1]
               + (1 - a) * b * d[v0 + 1, u0] + a * b * d[v0 + 1, u0 + 1])
    return out


def intrinsics_from_hfov(width_px: int, height_px: int, hfov_rad: float) -> np.ndarray:
    """Intrinsic matrix K (3, 3) for square pixels, horizontal FOV kept, principal point at the image centre."""
    fx = 0.5 * width_px / math.tan(0.5 * hfov_rad)
    return np.array([[fx, 0.0, 0.5 * (width_px - 1)], [0.0, fx, 0.5 * (height_px - 1)], [0.0, 0.0, 1.0]])


@dataclass
class PinholeCamera:
    """A pinhole camera with its mount on the body.

    Attributes
    ----------
    width_px, height_px : int
    K : (3, 3) float64 intrinsics (pixels); default: 64 deg horizontal FOV, centred
    dist_coeffs : (5,) float64, OpenCV order (k1, k2, p1, p2, k3); zeros = ideal pinhole
    C_bc : (3, 3) float64, camera -> body
    lever_arm_b_m : (3,) float64, camera centre in body axes relative to the body origin, m
    """

    width_px: int = 640
    height_px: int = 480
    K: np.ndarray | None = None
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(5))
    C_bc: np.ndarray = field(default_factory=lambda: C_BC_NADIR.copy())
    lever_arm_b_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        self.width_px = int(self.width_px)
        self.height_px = int(self.height_px)
        if self.width_px < 1 or self.height_px < 1:
            raise ValidationError("camera size", "positive pixels", (self.width_px, self.height_px))
        if self.K is None:
            self.K = intrinsics_from_hfov(self.width_px, self.height_px, math.radians(64.0))
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        d = np.zeros(5)
        dc = np.asarray(self.dist_coeffs, dtype=np.float64).ravel()
        if dc.size not in (4, 5):
            raise ValidationError("dist_coeffs", "4 or 5 coefficients (k1, k2, p1, p2[, k3])", dc.size)
        d[: dc.size] = dc
        self.dist_coeffs = d
        self.C_bc = np.asarray(self.C_bc, dtype=np.float64).reshape(3, 3)
        self.lever_arm_b_m = np.asarray(self.lever_arm_b_m, dtype=np.float64).reshape(3)

    # -- construction ---------------------------------------------------------------------------
    @classmethod
    def from_fov(cls, width_px: int, height_px: int, hfov_deg: float = 64.0, **kw) -> "PinholeCamera":
        """Camera with square pixels and horizontal field of view ``hfov_deg``."""
        return cls(width_px, height_px, intrinsics_from_hfov(width_px, height_px, math.radians(hfov_deg)), **kw)

    @classmethod
    def from_config(cls, cfg) -> "PinholeCamera":
        """The NOMINAL camera of the scenario's ``[camera]`` section (what the estimator assumes).

        ``cfg`` is a :class:`oins.render.config.CameraConfig` (None = defaults); its calibration
        error keys are ignored here (see :meth:`true_from_config`).
        """
        return cls._from_config(cfg, truth=False)

    @classmethod
    def true_from_config(cls, cfg) -> "PinholeCamera":
        """The TRUE camera of ``[camera]`` (what renders the frames and scores against truth):
        the nominal one with the calibration errors of the section applied (seed 2.3, eq 24-32).

        ``fx_true = fx (1 + focal_error_ppm 1e-6)`` (fy likewise), ``(cx, cy)_true = (cx, cy) +
        principal_point_error_px``, ``C_bc_true = C_bc R(boresight_error_deg)`` (a rotation
        vector about the nominal camera axes), ``dist_true = dist_coeffs + dist_coeffs_error``.
        """
        return cls._from_config(cfg, truth=True)

    @classmethod
    def _from_config(cls, cfg, truth: bool) -> "PinholeCamera":
        if cfg is None:
            from oins.render.config import CameraConfig

            cfg = CameraConfig()
        C_bc = C_BC_NADIR @ Rotation.from_rotvec(np.radians(cfg.boresight_deg)).as_matrix()
        K = intrinsics_from_hfov(cfg.width_px, cfg.height_px, math.radians(cfg.hfov_deg))
        dist = np.zeros(5)
        dist[: len(cfg.dist_coeffs)] = cfg.dist_coeffs
        if truth:
            scale = 1.0 + 1e-6 * cfg.focal_error_ppm
            K[0, 0] *= scale
            K[1, 1] *= scale
            K[0, 2] += cfg.principal_point_error_px[0]
            K[1, 2] += cfg.principal_point_error_px[1]
            C_bc = C_bc @ Rotation.from_rotvec(np.radians(cfg.boresight_error_deg)).as_matrix()
            dist[: len(cfg.dist_coeffs_error)] += cfg.dist_coeffs_error
        return cls(cfg.width_px, cfg.height_px, K, dist_coeffs=dist, C_bc=C_bc, lever_arm_b_m=np.array(cfg.lever_arm_b_m))

    def summary(self) -> dict:
        """The camera's parameters as plain numbers (for ``metrics.json``): ``fx_px, fy_px, cx_px,
        cy_px``, ``boresight_deg`` (rotation vector of ``C_BC_NADIR^T C_bc`` about the camera axes),
        ``dist_coeffs`` and ``lever_arm_b_m``."""
        K = self.K
        bore = np.degrees(Rotation.from_matrix(C_BC_NADIR.T @ self.C_bc).as_rotvec())
        return {"fx_px": float(K[0, 0]), "fy_px": float(K[1, 1]), "cx_px": float(K[0, 2]), "cy_px": float(K[1, 2]),
                "boresight_deg": [float(x) for x in bore], "dist_coeffs": [float(x) for x in self.dist_coeffs],
                "lever_arm_b_m": [float(x) for x in self.lever_arm_b_m]}

    # -- geometry -------------------------------------------------------------------------------
    @property
    def hfov_rad(self) -> float:
        """Horizontal field of view (edge to edge of the pixel grid), rad."""
        return 2.0 * math.atan(0.5 * self.width_px / self.K[0, 0])

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view, rad."""
        return 2.0 * math.atan(0.5 * self.height_px / self.K[1, 1])

    @property
    def distorted(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0.0))

    def distort_normalized(self, xn: np.ndarray, yn: np.ndarray):
        """Apply the OpenCV distortion model to normalised image coordinates (arrays)."""
        k1, k2, p1, p2, k3 = self.dist_coeffs
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        return xd, yd

    def project(self, points_c) -> tuple[np.ndarray, np.ndarray]:
        """Project camera-frame points to pixels.

        Parameters
        ----------
        points_c : (N, 3) float64, camera frame (OpenCV), m

        Returns
        -------
        uv : (N, 2) float64 pixel coordinates (NaN for points with z <= 0)
        depth : (N,) float64, z_c (distance along the optical axis), m
        """
        p = np.atleast_2d(np.asarray(points_c, dtype=np.float64))
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            zi = np.where(z > 0, 1.0 / z, np.nan)
        xn = p[:, 0] * zi
        yn = p[:, 1] * zi
        if self.distorted:
            xn, yn = self.distort_normalized(xn, yn)
        K = self.K
        uv = np.stack([K[0, 0] * xn + K[0, 1] * yn + K[0, 2], K[1, 1] * yn + K[1, 2]], axis=1)
        return uv, z.copy()

    def pixel_rays(self, uv) -> np.ndarray:
        """Camera-frame ray directions (N, 3) through pixels ``uv`` (N, 2), scaled so that z = 1.

        Distortion (if any) is removed with OpenCV's iterative ``undistortPoints``.
        """
        uv = np.atleast_2d(np.asarray(uv, dtype=np.float64))
        if self.distorted:
            xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist_coeffs,
                                     criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
            xy = xy.reshape(-1, 2).astype(np.float64)
        else:
            K = self.K
            yn = (uv[:, 1] - K[1, 2]) / K[1, 1]
            xn = (uv[:, 0] - K[0, 2] - K[0, 1] * yn) / K[0, 0]
            xy = np.stack([xn, yn], axis=1)
        return np.column_stack([xy, np.ones(len(xy))])

    def in_image(self, uv, margin_px: float = 0.0) -> np.ndarray:
        """(N,) bool: pixel coordinates inside the image (edges at -0.5 and W - 0.5), shrunk by ``margin_px``."""
        uv = np.atleast_2d(uv)
        lo = -0.5 + margin_px
        return ((uv[:, 0] >= lo) & (uv[:, 0] <= self.width_px - 0.5 - margin_px)
                & (uv[:, 1] >= lo) & (uv[:, 1] <= self.height_px - 0.5 - margin_px))
