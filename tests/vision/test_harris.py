"""Harris detector: response against OpenCV, NMS, sub-pixel accuracy, bucketing, validation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from oins.errors import ValidationError
from oins.vision import harris


@pytest.mark.parametrize("block_size,ksize,k", [(3, 3, 0.04), (5, 3, 0.06), (7, 5, 0.15), (4, 1, 0.1)])
def test_response_equals_opencv_cornerharris(texture, block_size, ksize, k):
    ours = harris.harris_response(texture, k=k, block_size=block_size, ksize=ksize)
    ref = cv2.cornerHarris(texture, block_size, ksize, k)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-5 * scale)


def test_response_float_image_equals_opencv(texture):
    img = texture.astype(np.float32) / 7.0
    np.testing.assert_allclose(harris.harris_response(img, 0.05, 5, 3), cv2.cornerHarris(img, 5, 3, 0.05),
                               rtol=0, atol=1e-5 * np.abs(cv2.cornerHarris(img, 5, 3, 0.05)).max())


def test_shi_tomasi_equals_opencv_min_eigenvalue(texture):
    ours = harris.shi_tomasi_response(texture, 5, 3)
    ref = cv2.cornerMinEigenVal(texture, 5, 3)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-4 * ref.max())


def test_k_outside_seed_range_is_rejected():
    with pytest.raises(ValidationError, match="k"):
        harris.HarrisParams(k=0.2)
    with pytest.raises(ValidationError, match="k"):
        harris.harris_response(np.zeros((10, 10), np.uint8), k=0.01)


def test_corner_of_a_square_is_found_where_it_is():
    img = np.zeros((100, 100), np.uint8)
    img[40:70, 30:60] = 200  # square: corners at pixel boundaries (29.5, 39.5) ... (59.5, 69.5)
    c = harris.detect(img, harris.HarrisParams(grid=(1, 1), max_per_cell=10, border_px=5))
    assert len(c) == 4
    truth = np.array([[29.5, 39.5], [59.5, 39.5], [29.5, 69.5], [59.5, 69.5]])
    d = np.linalg.norm(c.uv[:, None] - truth[None], axis=2).min(axis=0)
    # Harris peaks sit slightly inside the bright corner (the window's known bias), the
    # same for all four corners: their centroid is the square's centre.
    assert np.all(d < 2.5)
    np.testing.assert_allclose(c.uv.mean(axis=0), [44.5, 54.5], atol=1e-6)


def test_subpixel_positions_follow_a_subpixel_shift(texture):
    shift = np.array([0.37, -0.61])
    M = np.array([[1, 0, shift[0]], [0, 1, shift[1]]])
    moved = cv2.warpAffine(texture, M, texture.shape[::-1], flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    p = harris.HarrisParams()
    a = harris.detect(texture, p).uv
    b = harris.detect(moved, p).uv
    dist = np.linalg.norm(a[:, None] + shift - b[None], axis=2)
    nn = dist.min(axis=1)
    close = nn < 1.0
    assert close.mean() > 0.9
    assert np.median(nn[close]) < 0.15  # integer peaks would be off by ~0.5 px
    plain = harris.detect(texture, harris.HarrisParams(subpixel="none")).uv
    assert np.all(plain == np.round(plain))


def test_nms_keeps_corners_apart(texture):
    p = harris.HarrisParams(nms_radius_px=4, grid=(1, 1), max_per_cell=100000)
    c = harris.detect(texture, p)
    d = np.linalg.norm(c.uv[:, None] - c.uv[None], axis=2) + np.eye(len(c)) * 1e9
    assert d.min() > 4.0 - 1.0  # peaks >= 5 px apart on the grid, sub-pixel moves < 0.5 each


def test_bucketing_caps_each_cell_and_covers_the_frame(texture):
    p = harris.HarrisParams(grid=(8, 6), max_per_cell=5)
    c = harris.detect(texture, p)
    h, w = texture.shape
    cx = np.clip((np.round(c.uv[:, 0]) * 8 / w).astype(int), 0, 7)
    cy = np.clip((np.round(c.uv[:, 1]) * 6 / h).astype(int), 0, 5)
    counts = np.bincount(cy * 8 + cx, minlength=48)
    assert counts.max() <= 5
    assert (counts > 0).sum() >= 44  # nearly every cell has points
    assert np.all(np.diff(c.response) <= 0)  # strongest first


def test_border_is_respected(texture):
    c = harris.detect(texture, harris.HarrisParams(border_px=20))
    h, w = texture.shape
    assert c.uv[:, 0].min() >= 19.5 and c.uv[:, 1].min() >= 19.5
    assert c.uv[:, 0].max() <= w - 20.5 and c.uv[:, 1].max() <= h - 20.5


def test_blank_image_has_no_corners():
    assert len(harris.detect(np.full((64, 64), 128, np.uint8))) == 0


def test_one_dark_pixel_gives_one_corner_at_the_pixel():
    # The response of a single dark pixel is a 3x3 plateau of equal values: NMS must keep
    # one peak of a tie (the plateau's centre), not all nine.
    img = np.full((64, 64), 200, np.uint8)
    img[32, 27] = 0
    c = harris.detect(img, harris.HarrisParams(grid=(1, 1), max_per_cell=100, border_px=2))
    assert len(c) == 1
    np.testing.assert_allclose(c.uv[0], [27.0, 32.0], atol=1e-9)


def test_equal_peaks_within_the_nms_window_give_one_corner():
    # two equal isolated maxima 2 px apart (not a connected plateau): one survives, the first in row-major order
    R = np.zeros((40, 40), np.float32)
    R[20, 18] = R[20, 20] = 1.0
    R[5, 30] = 0.5  # a third, far away, stays
    rows, cols = harris.nms_peaks(R, 3, 0.0, 2)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(5, 30), (20, 18)]


def test_quadratic_refinement_equals_the_whole_map_formula(texture):
    # the fit reads only each peak's 3x3 neighbourhood (in float64): the values of converting the whole map
    R = harris.harris_response(texture)
    rows, cols = harris.nms_peaks(R, 3, 1e-8, 2)
    F = R.astype(np.float64)
    r, c = rows, cols
    f0 = F[r, c]
    fx, fy = 0.5 * (F[r, c + 1] - F[r, c - 1]), 0.5 * (F[r + 1, c] - F[r - 1, c])
    fxx, fyy = F[r, c + 1] - 2.0 * f0 + F[r, c - 1], F[r + 1, c] - 2.0 * f0 + F[r - 1, c]
    fxy = 0.25 * (F[r + 1, c + 1] - F[r + 1, c - 1] - F[r - 1, c + 1] + F[r - 1, c - 1])
    det = fxx * fyy - fxy * fxy
    ok = det > 0
    safe = np.where(ok, det, 1.0)
    du = np.clip(np.where(ok, -(fyy * fx - fxy * fy) / safe, 0.0), -0.5, 0.5)
    dv = np.clip(np.where(ok, -(fxx * fy - fxy * fx) / safe, 0.0), -0.5, 0.5)
    assert len(rows) > 50
    np.testing.assert_array_equal(harris.refine_quadratic(R, rows, cols), np.column_stack([c + du, r + dv]))
