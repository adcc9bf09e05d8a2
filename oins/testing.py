"""Test helpers for users' own CI (and ours): synthetic images, rendered segments, front-end scores.

Import in a ``conftest.py``::

    from oins.testing import *  # noqa: F401,F403  (fixtures: oins_texture, ...)

Helpers
-------
make_texture(rng, shape_hw)        procedural grey texture with corners (uint8)
warp_homography(image, H, size)    warped copy of an image
apply_homography(H, uv)            exact correspondences of pixels under H
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest


def make_texture(rng: np.random.Generator, shape_hw=(600, 800)) -> np.ndarray:
    """Multi-octave value noise plus sharp-edged patches (fields, roads): (H, W) uint8."""
    h, w = shape_hw
    img = np.zeros((h, w), np.float32)
    for octave, amp in ((8, 1.0), (24, 0.6), (64, 0.4), (160, 0.25)):
        small = rng.random((max(2, h * octave // 800), max(2, w * octave // 800))).astype(np.float32)
        img += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    n_poly = max(1, int(250 * h * w / (600 * 800)))
    for _ in range(n_poly):  # polygons with hard edges make corners
        c = rng.uniform([0, 0], [w, h])
        pts = (c + rng.normal(0, 12, (4, 2))).astype(np.int32)
        cv2.fillConvexPoly(img, pts, float(rng.uniform(0.0, 2.5)))
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    img -= img.min()
    img *= 255.0 / max(float(img.max()), 1e-12)
    return img.astype(np.uint8)


def warp_homography(image: np.ndarray, H: np.ndarray, size_wh) -> np.ndarray:
    """Warp ``image`` by the homography ``H`` (source px -> destination px), bicubic, reflected border."""
    return cv2.warpPerspective(image, np.asarray(H, float), tuple(size_wh), flags=cv2.INTER_CUBIC,
                               borderMode=cv2.BORDER_REFLECT)


def apply_homography(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map pixels (N, 2) through the homography ``H`` (3, 3): (N, 2)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    q = np.column_stack([uv, np.ones(len(uv))]) @ np.asarray(H, float).T
    return q[:, :2] / q[:, 2:]


@pytest.fixture(scope="session")
def oins_texture() -> np.ndarray:
    """A fixed 800 x 600 procedural texture (seed 42)."""
    return make_texture(np.random.default_rng(42))
