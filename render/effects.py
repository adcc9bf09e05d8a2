"""Optional image effects of the camera: blur, sensor noise, JPEG compression (in that order).

Blur models optics and motion (Gaussian, sigma in pixels); noise is additive Gaussian in
grey levels, drawn from the generator passed in; JPEG passes the frame through OpenCV's
encoder at the given quality (the seed's camera delivers compressed video).
"""

from __future__ import annotations

import cv2
import numpy as np

from oins.errors import OinsError


def apply_effects(rgb: np.ndarray, rng: np.random.Generator | None = None, noise_sigma_dn: float = 0.0,
                  blur_sigma_px: float = 0.0, jpeg_quality: int = 0) -> np.ndarray:
    """Return a new (H, W, 3) uint8 image with the effects applied (the input is not changed).

    ``rng`` is required when ``noise_sigma_dn > 0``.
    """
    out = rgb
    if blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigmaX=blur_sigma_px, sigmaY=blur_sigma_px,
                               borderType=cv2.BORDER_REPLICATE)
    if noise_sigma_dn > 0:
        if rng is None:
            raise OinsError("apply_effects: sensor noise needs a numpy Generator")
        noisy = out.astype(np.float32) + rng.normal(0.0, noise_sigma_dn, out.shape).astype(np.float32)
        out = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    if jpeg_quality > 0:
        ok, buf = cv2.imencode(".jpg", out[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:
            raise OinsError("apply_effects: JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1]
    return np.ascontiguousarray(out) if out is not rgb else rgb.copy()
