"""Descriptors and matching on warped copies of a texture (exact correspondences by homography)."""

from __future__ import annotations

import numpy as np
import pytest

from oins.errors import ValidationError
from oins.vision import harris
from oins.vision.descriptors import DescriptorParams, Describer
from oins.vision.matching import match, verify

from oins.testing import apply_homography as apply_h
from oins.testing import warp_homography as warp

CROP = (slice(60, 540), slice(80, 720))  # 640 x 480 window of the 800 x 600 texture
T = np.array([[1.0, 0, 80], [0, 1, 60], [0, 0, 1]])


def _pair(texture, H):
    a = texture[CROP]
    b = warp(texture, H, texture.shape[::-1])[CROP]
    return a, b, np.linalg.inv(T) @ H @ T


H_SMALL = np.array([[1.0, 0.02, 3.3], [-0.015, 1.0, -2.7], [1e-6, 0, 1]])


def _features(img, kind="orb"):
    c = harris.detect(img)
    d = Describer(DescriptorParams(kind=kind))
    desc, keep = d.compute(img, c.uv)
    return c.uv[keep], desc


@pytest.mark.parametrize("kind", ["orb", "sift"])
def test_matches_follow_the_true_homography(texture, kind):
    a, b, H = _pair(texture, H_SMALL)
    u1, d1 = _features(a, kind)
    u2, d2 = _features(b, kind)
    m = match(d1, d2, ratio=0.8)
    assert len(m) > 150
    err = np.linalg.norm(apply_h(H, u1[m.i1]) - u2[m.i2], axis=1)
    assert np.mean(err < 1.0) >= 0.95
    assert np.median(err) < 0.3
    inl = verify(u1[m.i1], u2[m.i2], "homography", 1.5)
    assert np.mean(err[inl] < 1.0) >= 0.99


def test_descriptor_keep_indices_and_shapes(texture):
    img = texture[CROP]
    uv = np.array([[3.0, 3.0], [100.0, 100.0], [320.5, 240.25], [639.0, 10.0]])
    desc, keep = Describer().compute(img, uv)
    assert keep.tolist() == [1, 2] and desc.shape == (2, 32) and desc.dtype == np.uint8
    desc, keep = Describer(DescriptorParams(kind="sift")).compute(img, uv)
    assert keep.tolist() == [1, 2] and desc.shape == (2, 128)
    with pytest.raises(ValidationError, match="kind"):
        DescriptorParams(kind="surf")


def test_window_restricts_candidates_and_agrees_with_dense(texture):
    a, b, H = _pair(texture, H_SMALL)
    u1, d1 = _features(a)
    u2, d2 = _features(b)
    dense = match(d1, d2, ratio=0.8)
    win = match(d1, d2, ratio=0.8, pred_uv1=apply_h(H, u1), uv2=u2, window_px=10.0)
    err = np.linalg.norm(apply_h(H, u1[win.i1]) - u2[win.i2], axis=1)
    assert np.all(err <= 10.0)  # never outside the window
    assert len(win) >= len(dense)  # fewer competitors: the ratio test passes more often
    assert np.mean(err < 1.0) >= 0.97
    # a prediction far off finds nothing within the window
    none = match(d1, d2, pred_uv1=apply_h(H, u1) + 500.0, uv2=u2, window_px=10.0)
    assert len(none) == 0


def test_sparse_path_equals_dense_path_with_a_huge_window(texture):
    a, b, _ = _pair(texture, H_SMALL)
    u1, d1 = _features(a)
    u2, d2 = _features(b)
    dense = match(d1, d2, ratio=0.8)
    sparse = match(d1, d2, ratio=0.8, pred_uv1=u1, uv2=u2, window_px=1e6)
    common = set(zip(dense.i1.tolist(), dense.i2.tolist())) & set(zip(sparse.i1.tolist(), sparse.i2.tolist()))
    assert len(common) >= 0.98 * max(len(dense), len(sparse))  # only distance ties may differ


def test_mutual_check_and_ratio():
    d1 = np.array([[0] * 32, [255] * 32, [15] * 32], np.uint8)
    d2 = np.array([[0] * 32, [1] * 32, [254] * 32], np.uint8)
    m = match(d1, d2, ratio=1.0, mutual=True)
    # row 2 (0b1111) is nearest to d2[1] (0b0001) but d2[1] prefers row 0 -> dropped by mutual
    pairs = set(zip(m.i1.tolist(), m.i2.tolist()))
    assert pairs == {(0, 0), (1, 2)}
    m = match(d1, d2, ratio=0.5, mutual=False)
    # row 0: best 0 (d2[0]), second 32 (d2[1]) -> kept; row 2: best 96, second 128 -> ratio 0.75 rejected
    assert (0, 0) in set(zip(m.i1.tolist(), m.i2.tolist()))
    assert 2 not in m.i1.tolist()


def test_ransac_removes_injected_outliers(texture):
    rng = np.random.default_rng(3)
    u1 = rng.uniform(0, 640, (200, 2))
    u2 = apply_h(H_SMALL, u1) + rng.normal(0, 0.2, (200, 2))
    bad = rng.choice(200, 40, replace=False)
    u2[bad] += rng.uniform(5, 50, (40, 2)) * rng.choice([-1, 1], (40, 2))
    for model in ("homography", "fundamental"):
        inl = verify(u1, u2, model, 1.5)
        assert not inl[bad].any() if model == "homography" else inl[bad].mean() < 0.2
        assert inl[np.setdiff1d(np.arange(200), bad)].mean() > 0.95
    assert not verify(u1[:3], u2[:3]).any()
    with pytest.raises(ValidationError):
        verify(u1, u2, "affine")


def test_best_two_integer_code_orders_as_the_lexsort():
    # Hamming distances are integers: the one-key sort must give the 3-key lexsort's picks, ties included
    from oins.vision.matching import _best_two

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(1, 400))
        pairs = np.unique(rng.integers(0, 60, (n, 2)), axis=0)
        keys, other = pairs[:, 0], pairs[:, 1]
        perm = rng.permutation(len(keys))
        keys, other = keys[perm], other[perm]
        dist = rng.integers(0, 6, len(keys)).astype(np.float64)  # many ties
        fast = _best_two(keys, other, dist, 257)
        slow = _best_two(keys, other, dist)
        for a, b in zip(fast, slow):
            np.testing.assert_array_equal(a, b)
