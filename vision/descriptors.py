"""Descriptors computed at given corners: ORB/BRIEF (binary, default) or SIFT (float).

The detector decides where points are (Harris, :mod:`oins.vision.harris`); this module
only describes them, so the same corners can be described either way. The orientation is
fixed to 0 by default ("upright"): a down-looking camera rotates slowly between frames,
and upright descriptors are more distinctive. Points too close to the border to be
described are dropped; :meth:`Describer.compute` returns the indices it kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from oins.errors import ValidationError

KINDS = ("orb", "sift")


@dataclass(frozen=True)
class DescriptorParams:
    """``kind``: ``"orb"`` (rBRIEF, 256 bits) or ``"sift"`` (128 floats); ``patch_px``: support size;
    ``upright``: orientation fixed to 0 instead of estimated."""

    kind: str = "orb"
    patch_px: int = 31
    upright: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValidationError("descriptor.kind", " or ".join(repr(k) for k in KINDS), self.kind)
        if self.patch_px < 7:
            raise ValidationError("descriptor.patch_px", ">= 7", self.patch_px)


class Describer:
    """Descriptor extractor at given pixel positions."""

    def __init__(self, params: DescriptorParams | None = None):
        self.params = params or DescriptorParams()
        p = self.params
        if p.kind == "orb":
            self._cv = cv2.ORB_create(nfeatures=100000, nlevels=1, edgeThreshold=p.patch_px,
                                      patchSize=p.patch_px)
            self.norm = cv2.NORM_HAMMING
            self.binary = True
        else:
            self._cv = cv2.SIFT_create()
            self.norm = cv2.NORM_L2
            self.binary = False
        self._orient = None if p.upright else cv2.ORB_create(nlevels=1, edgeThreshold=p.patch_px,
                                                              patchSize=p.patch_px)

    def _angles(self, gray: np.ndarray, uv: np.ndarray) -> np.ndarray:
        if self.params.upright:
            return np.zeros(len(uv))
        # Intensity-centroid orientation (as ORB), over a disc of the patch radius.
        r = self.params.patch_px // 2
        h, w = gray.shape
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        disc = (xx**2 + yy**2) <= r * r
        g = gray.astype(np.float64)
        out = np.zeros(len(uv))
        for i, (u, v) in enumerate(np.rint(uv).astype(int)):
            if r <= u < w - r and r <= v < h - r:
                patch = g[v - r:v + r + 1, u - r:u + r + 1] * disc
                out[i] = np.degrees(np.arctan2((patch * yy).sum(), (patch * xx).sum())) % 360.0
        return out

    def compute(self, image: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Describe the points ``uv`` (N, 2) px of a grey (H, W) or RGB image.

        Returns
        -------
        desc : (M, 32) uint8 (ORB) or (M, 128) float32 (SIFT)
        keep : (M,) int indices into ``uv`` of the described points (M <= N), increasing.
        """
        from oins.vision.harris import to_gray

        gray = to_gray(image)
        if gray.dtype != np.uint8:
            gray = np.clip(gray, 0, 255).astype(np.uint8)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        dim, dt = (32, np.uint8) if self.binary else (128, np.float32)
        if len(uv) == 0:
            return np.zeros((0, dim), dt), np.zeros(0, dtype=np.int64)
        angles = self._angles(gray, uv)
        size = float(self.params.patch_px) if self.binary else self.params.patch_px / 2.0
        kps = [cv2.KeyPoint(u, v, size, a, 0.0, 0, i)  # Python floats: the same values, 3x faster
               for i, ((u, v), a) in enumerate(zip(uv.tolist(), np.asarray(angles, float).tolist()))]
        if not self.binary:
            # SIFT describes anywhere; drop points whose support leaves the image, as for ORB.
            h, w = gray.shape
            m = self.params.patch_px / 2.0
            kps = [k for k in kps if m <= k.pt[0] < w - m and m <= k.pt[1] < h - m]
        kps_out, desc = self._cv.compute(gray, kps)
        if desc is None or len(kps_out) == 0:
            return np.zeros((0, dim), dt), np.zeros(0, dtype=np.int64)
        keep = np.array([k.class_id for k in kps_out], dtype=np.int64)
        order = np.argsort(keep, kind="stable")
        return np.ascontiguousarray(desc[order]), keep[order]
