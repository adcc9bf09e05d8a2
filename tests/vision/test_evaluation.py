"""Detector metrics on synthetic cases with known answers, and the detector registry."""

from __future__ import annotations

import numpy as np
import pytest

from oins.errors import ValidationError
from oins.testing import warp_homography
from oins.vision import detectors
from oins.vision.evaluation import DepthWarp, HomographyWarp, aggregate, evaluate_pair

SHIFT = np.array([[1.0, 0, 10.0], [0, 1, 0], [0, 0, 1]])  # image 2 = image 1 moved 10 px right


def test_metrics_known_answer():
    warp = HomographyWarp(SHIFT, (100, 100), (100, 100))
    kp1 = np.array([[20, 20], [40, 40], [60, 60], [20, 80], [95, 50.0]])  # last: leaves image 2
    kp2 = np.array([[31, 20], [50, 42], [80, 10], [5, 5.0]])  # last: comes from outside image 1
    # descriptors chosen so that mutual NN pairs kp1[i] <-> kp2[i], i = 0..2, and kp1[3] matches nothing
    d1 = np.zeros((5, 32), np.uint8)
    d2 = np.zeros((4, 32), np.uint8)
    d1[0, 0] = d2[0, 0] = 0b11111111
    d1[1, 1] = d2[1, 1] = 0b11111111
    d1[2, 2] = d2[2, 2] = 0b11111111
    d1[3, 3:8] = 0b11111111
    r = evaluate_pair(kp1, kp2, warp, d1, d2, eps_px=3.0)
    # shared: 4 of kp1, 3 of kp2; repeated: kp1[0], kp1[1] and kp2[0], kp2[1]
    assert (r["n1"], r["n2"]) == (4, 3)
    assert r["repeatability"] == pytest.approx(4 / 7)
    assert r["localization_error_px"] == pytest.approx((1 + 2 + 1 + 2) / 4)
    # matches: (0,0) err 1, (1,1) err 2, (2,2) err |(70,60)-(80,10)|; kp1[3] has no mutual partner
    assert r["n_matches"] == 3
    assert r["mma"] == pytest.approx({"1": 1 / 3, "3": 2 / 3, "5": 2 / 3})
    assert r["matching_score"] == pytest.approx(2 / 3.5)
    agg = aggregate([r, r])
    assert agg["pairs"] == 2 and agg["repeatability"] == pytest.approx(4 / 7)


def test_identical_keypoints_are_fully_repeatable():
    rng = np.random.default_rng(0)
    kp = rng.uniform(0, 85, (50, 2))
    r = evaluate_pair(kp, kp + [10, 0], HomographyWarp(SHIFT, (100, 100), (100, 100)))
    assert r["repeatability"] == 1.0 and r["localization_error_px"] == pytest.approx(0, abs=1e-9)


def test_depth_warp_of_a_plane_equals_its_homography():
    # Two nadir cameras over flat ground: the depth warp must give the plane's homography.
    K = np.array([[500.0, 0, 99.5], [0, 500, 74.5], [0, 0, 1]])
    C = np.diag([1.0, -1.0, -1.0])  # camera z down, y south (ENU world)
    p1 = np.array([0.0, 0.0, 1000.0])
    p2 = np.array([20.0, 10.0, 1000.0])
    depth = np.full((150, 200), 1000.0, np.float32)
    w = DepthWarp(depth, (p1, C), depth, (p2, C), K)
    uv = np.array([[50.0, 40.0], [120.3, 77.7]])
    uv2, ok = w.forward(uv)
    # ground shift (20 E, 10 N) seen from 1000 m: image moves (-10, +5) px
    np.testing.assert_allclose(uv2, uv + [-10.0, 5.0], atol=1e-9)
    assert ok.all()
    # occlusion: a different depth in frame 2 where the point lands -> invisible
    d2 = depth.copy()
    d2[80:84, 108:113] = 500.0
    _, ok = DepthWarp(depth, (p1, C), d2, (p2, C), K).forward(uv)
    assert ok.tolist() == [True, False]


def test_all_detectors_run_and_harris_is_repeatable_under_a_warp(oins_texture):
    img1 = oins_texture[60:300, 80:400]
    H = np.array([[0.98, 0.03, 4.2], [-0.02, 1.01, -3.1], [2e-5, 0, 1]])
    img2 = warp_homography(img1, H, (320, 240))
    warp = HomographyWarp(H, (320, 240), (320, 240))
    res = {}
    for name in detectors.DETECTORS:
        if not detectors.available(name):
            with pytest.raises(ValidationError, match="akaze"):
                detectors.get(name)(img1, 300)
            continue
        uv1, d1 = detectors.get(name)(img1, 300)
        uv2, d2 = detectors.get(name)(img2, 300)
        assert 0 < len(uv1) <= 300 and len(d1) == len(uv1)
        res[name] = evaluate_pair(uv1, uv2, warp, d1, d2)
    assert res["harris"]["repeatability"] > 0.6
    assert res["harris"]["mma"]["3"] > 0.8
    with pytest.raises(ValidationError, match="detectors"):
        detectors.parse_list("harris,surf")


def test_average_precision_known_answers():
    from oins.vision.evaluation import average_precision

    # ranked: correct, wrong, correct, correct; 4 keypoints have a correct partner
    assert average_precision([0, 1, 2, 3], [True, False, True, True], 4) == pytest.approx((1 + 2 / 3 + 3 / 4) / 4)
    # order of the input does not matter, only the distances
    assert average_precision([3, 1, 0, 2], [True, False, True, True], 4) == pytest.approx((1 + 2 / 3 + 3 / 4) / 4)
    # equal distances enter together: P = 1/2 at R = 1/2, then P = 2/3 at R = 1
    assert average_precision([1, 1, 2], [True, False, True], 2) == pytest.approx(0.5 * 0.5 + 0.5 * 2 / 3)
    assert average_precision([1, 2], [True, True], 2) == 1.0
    assert average_precision([1, 2], [False, False], 2) == 0.0
    assert np.isnan(average_precision([], [], 0))


def test_map_of_a_constructed_pair():
    """Nearest-neighbour matching of 1-D float descriptors with a known ranking, both directions."""
    warp = HomographyWarp(SHIFT, (100, 100), (100, 100))
    kp1 = np.array([[20.0, 20], [40, 40], [60, 60], [20, 80]])
    kp2 = kp1 + [10.0, 0.0]  # every keypoint has its partner exactly
    d1 = np.zeros((4, 128), np.float32)
    d2 = np.zeros((4, 128), np.float32)
    d1[:, 0] = [0, 10, 20, 30]
    d2[:, 0] = [0, 14, 11, 33]
    # 1 -> 2: NN (0,0) d0 ok, (1,2) d1 wrong, (3,3) d3 ok, (2,1) d6 wrong: AP = (1 + 2/3) / 4
    # 2 -> 1: NN (0,0) d0 ok, (2,1) d1 wrong, (3,3) d3 ok, (1,1) d4 ok:   AP = (1 + 2/3 + 3/4) / 4
    r = evaluate_pair(kp1, kp2, warp, d1, d2)
    assert r["repeatability"] == 1.0 and (r["kp1"], r["kp2"]) == (4, 4)
    assert r["map"] == pytest.approx(0.5 * ((1 + 2 / 3) / 4 + (1 + 2 / 3 + 3 / 4) / 4))
    # perfect descriptors give 1, and aggregate averages it
    assert evaluate_pair(kp1, kp2, warp, d1, d1)["map"] == 1.0
    assert aggregate([r, evaluate_pair(kp1, kp2, warp, d1, d1)])["map"] == pytest.approx(0.5 * (r["map"] + 1.0))


@pytest.mark.parametrize("budget", [300, 1000])
def test_every_detector_honours_and_reaches_the_budget(oins_texture, budget):
    """Equal keypoint budgets (SuperPoint protocol): at most k, and k where the image allows
    (the 800x600 texture has thousands of corners; before the adaptive threshold Harris gave 411 of 1000)."""
    for name in detectors.DETECTORS:
        if not detectors.available(name):
            continue
        uv, desc = detectors.get(name)(oins_texture, budget)
        assert len(uv) == budget and len(desc) == budget, name


def test_budget_is_a_cap_on_a_poor_image():
    """A frame with a handful of corners: every detector returns what it finds, never more than k."""
    img = np.full((240, 320), 100, np.uint8)
    img[60:120, 80:160] = 180
    img[150:200, 200:260] = 30
    for name in detectors.DETECTORS:
        if not detectors.available(name):
            continue
        uv, desc = detectors.get(name)(img, 300)
        assert len(uv) == len(desc) < 300, name
