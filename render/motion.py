"""Image motion during the exposure: motion blur and the rolling shutter's skew.

:func:`image_motion_px` gives, for every pixel, the displacement (px) of the ground point it
sees between two camera poses (back-projection with the rendered depth, projection with the
true camera). With ``d`` the displacement over the exposure ``[t - T/2, t + T/2]``:

- motion blur: the image is the mean of ``n = ceil(max |d|) + 1`` copies resampled along
  ``d`` (a box filter along the local motion); skipped below 0.05 px;
- rolling shutter: row ``v`` is read at ``t + (v / (H - 1) - 1/2) t_ro`` (``[camera]
  rolling_shutter_s`` = ``t_ro``), so the pixel shows what the global-shutter frame at
  ``t`` showed at ``q - w(q) (v / (H - 1) - 1/2)``, ``w`` the motion over ``t_ro``.
Pixels without terrain (depth 0) do not move.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Below this motion (px) the blur is not applied.
MIN_BLUR_PX = 0.05
MAX_BLUR_SAMPLES = 32


def image_motion_px(depth_m, rays_c, camera, pos0_e, C0_ec, pos1_e, C1_ec, step_px: int = 8) -> np.ndarray:
    """(H, W, 2) displacement, px, of each pixel's ground point from pose 0 to pose 1, computed on
    every ``step_px``-th pixel and interpolated bilinearly (the motion field of terrain seen from
    above is smooth; 1 = every pixel).

    ``depth_m`` (H, W) z-depth at pose 0, ``rays_c`` (H, W, 3) pixel rays (z = 1) of ``camera``;
    positions (3,) ECEF m, ``C_ec`` (3, 3) camera -> ECEF.
    """
    H, W = depth_m.shape
    if step_px > 1:
        rows = np.unique(np.r_[np.arange(0, H, step_px), H - 1])
        cols = np.unique(np.r_[np.arange(0, W, step_px), W - 1])
        dep = depth_m[np.ix_(rows, cols)]
        d = _motion_at(dep, rays_c[np.ix_(rows, cols)], rows, cols, camera, pos0_e, C0_ec, pos1_e, C1_ec)
        # bilinear interpolation from the sample grid to every pixel
        fr = np.interp(np.arange(H), rows, np.arange(len(rows))).astype(np.float32)
        fc = np.interp(np.arange(W), cols, np.arange(len(cols))).astype(np.float32)
        mc, mr = np.meshgrid(fc, fr)
        out = np.stack([cv2.remap(d[..., k].astype(np.float32), mc, mr, cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_REPLICATE) for k in range(2)], axis=2)
        out[depth_m <= 0] = 0.0
        return out
    return _motion_at(depth_m, rays_c, np.arange(H), np.arange(W), camera, pos0_e, C0_ec, pos1_e, C1_ec)


def _motion_at(depth_m, rays_c, rows, cols, camera, pos0_e, C0_ec, pos1_e, C1_ec):
    h, w = depth_m.shape
    X_c0 = rays_c.reshape(-1, 3) * depth_m.reshape(-1, 1).astype(np.float64)
    X_e = pos0_e + X_c0 @ C0_ec.T
    X_c1 = (X_e - pos1_e) @ C1_ec
    uv1, _ = camera.project(X_c1)
    uu, vv = np.meshgrid(np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64))
    d = uv1.reshape(h, w, 2) - np.stack([uu, vv], axis=2)
    d[depth_m <= 0] = 0.0
    return np.nan_to_num(d, nan=0.0)


def _base_maps(h, w):
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return uu, vv


def motion_blur(img: np.ndarray, d_px: np.ndarray) -> np.ndarray:
    """Box blur of ``img`` (H, W, C) float32 along the displacement ``d_px`` (H, W, 2) over the exposure."""
    m = float(np.max(np.hypot(d_px[..., 0], d_px[..., 1]))) if d_px.size else 0.0
    if m < MIN_BLUR_PX:
        return img
    n = min(int(math.ceil(m)) + 1, MAX_BLUR_SAMPLES)
    uu, vv = _base_maps(*img.shape[:2])
    acc = np.zeros_like(img, dtype=np.float32)
    for k in range(n):
        f = np.float32(k / (n - 1) - 0.5)
        acc += cv2.remap(img, uu - f * d_px[..., 0].astype(np.float32), vv - f * d_px[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(img.shape)
    return acc / np.float32(n)


def rolling_shutter(img: np.ndarray, w_px: np.ndarray) -> np.ndarray:
    """Resample ``img`` (H, W, C) float32 as read row by row; ``w_px`` (H, W, 2) is the image
    motion over the whole readout (first to last row)."""
    h = img.shape[0]
    uu, vv = _base_maps(*img.shape[:2])
    frac = (np.arange(h, dtype=np.float32) / max(h - 1, 1) - 0.5)[:, None]
    return cv2.remap(img, uu - frac * w_px[..., 0].astype(np.float32), vv - frac * w_px[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(img.shape)
