"""kornia backend (extra oins[kornia]): its Harris keypoints agree with the OpenCV backend; its SIFT
descriptors are kornia's own, not OpenCV's (the README says so)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("kornia")

from oins.testing import apply_homography, warp_homography  # noqa: E402
from oins.vision import harris  # noqa: E402
from oins.vision import kornia_backend as kb  # noqa: E402
from oins.vision.matching import match  # noqa: E402


@pytest.mark.parametrize("block_size", [3, 4, 5])
def test_response_equals_opencv_backend(oins_texture, block_size):
    R = harris.harris_response(oins_texture, 0.06, block_size, 3)
    Rk = kb.harris_response_batch(oins_texture, 0.06, block_size).numpy()[0]
    np.testing.assert_allclose(Rk, R, rtol=0, atol=1e-5 * np.abs(R).max())


def test_keypoint_sets_overlap(oins_texture):
    frames = np.stack([oins_texture[:240, :320], oins_texture[200:440, 300:620], oins_texture[360:600, 480:800]])
    batch = kb.detect_batch(frames)
    for img, ck in zip(frames, batch):
        c = harris.detect(img)
        d = np.linalg.norm(c.uv[:, None] - ck.uv[None], axis=2).min(axis=1)
        assert len(c) > 50 and abs(len(ck) - len(c)) <= 0.05 * len(c)
        assert np.mean(d < 0.1) >= 0.95


def test_batched_sift_descriptors_match_under_a_warp(oins_texture):
    H = np.array([[1.0, 0.02, 3.3], [-0.015, 1.0, -2.7], [1e-6, 0, 1]])
    a = oins_texture[60:300, 80:400]
    b = warp_homography(a, H, (320, 240))
    ua, ub = harris.detect(a).uv, harris.detect(b).uv
    da, ka = kb.sift_descriptors(a, ua)
    db, kb_ = kb.sift_descriptors(b, ub)
    m = match(da, db, ratio=0.8)
    err = np.linalg.norm(apply_homography(H, ua[ka][m.i1]) - ub[kb_][m.i2], axis=1)
    assert len(m) > 50 and np.mean(err < 1.0) > 0.9


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_keypoint_sets_overlap_on_rendered_frames():
    from oins.testing import render_segment

    seg = render_segment("demo", duration_s=3.0)  # shared with the regress tests (cached per process)
    gray = np.stack([harris.to_gray(f.rgb) for f in seg.frames[:4]])
    for img, ck in zip(gray, kb.detect_batch(gray)):
        c = harris.detect(img)
        d = np.linalg.norm(c.uv[:, None] - ck.uv[None], axis=2).min(axis=1)
        assert len(c) > 100 and np.mean(d < 0.1) >= 0.95


def test_sift_descriptors_are_not_opencvs(oins_texture):
    """The README states that kornia's descriptors differ from OpenCV's SIFT at the same corners:
    keep that statement true (measured: median cosine 0.59, no mutual nearest neighbour on its own point)."""
    from oins.vision.descriptors import DescriptorParams, Describer

    a = oins_texture[60:300, 80:400]
    uv = harris.detect(a).uv
    dk, kk = kb.sift_descriptors(a, uv)
    dc, kc = Describer(DescriptorParams("sift", patch_px=32)).compute(a, uv)
    common = np.intersect1d(kk, kc)
    A = dk[np.searchsorted(kk, common)].astype(np.float64)
    B = dc[np.searchsorted(kc, common)].astype(np.float64)
    cos = np.sum(A * B, axis=1) / (np.linalg.norm(A, axis=1) * np.linalg.norm(B, axis=1))
    assert len(common) > 50
    assert np.median(cos) < 0.8  # the same descriptor would give > 0.99
    m = match(A.astype(np.float32), B.astype(np.float32), ratio=1.0, mutual=True)
    assert np.mean(m.i1 == m.i2) < 0.5
