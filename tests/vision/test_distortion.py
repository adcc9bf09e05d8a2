"""Scoring and the dataset's depth warp go through the lens distortion (OpenCV model).

Oracles: OpenCV's ``projectPoints`` for the distorted pixels of known ground points. With
k1 = -0.1 a pinhole-only scoring misplaces points by pixels near the edges (the defect
of issue 12: match precision 24 % where it is 99 %).
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np

from oins.render.camera import PinholeCamera
from oins.vision.evaluation import DepthWarp
from oins.vision.frontend import FrontEndScorer, TruthCaster

K1 = -0.1
W, H = 320, 240
C_NADIR = np.diag([1.0, -1.0, -1.0])  # camera x east, y south, z down (ENU world)


def _camera():
    return PinholeCamera.from_fov(W, H, 64.0, dist_coeffs=np.array([K1, 0.01, 0.0, 0.0, 0.0]))


def _cv_project(X, cam_pos, C_wc, camera):
    """Distorted pixels of world points by OpenCV (the oracle)."""
    R = C_wc.T
    rvec, _ = cv2.Rodrigues(R)
    tvec = -R @ cam_pos
    uv, _ = cv2.projectPoints(X.reshape(-1, 1, 3), rvec, tvec, camera.K, camera.dist_coeffs)
    return uv.reshape(-1, 2)


def _plane_depth(height_m):
    return np.full((H, W), height_m, np.float32)  # flat ground seen at nadir: z_c = height everywhere


def _ground_points(rng, n, cam_pos, camera):
    """Points on the ground plane z = 0 seen by a nadir camera at ``cam_pos``, spread to the image edges."""
    uv = rng.uniform([8, 8], [W - 9, H - 9], (n, 2))
    rays = camera.pixel_rays(uv) @ C_NADIR.T
    s = -cam_pos[2] / rays[:, 2]
    return cam_pos + s[:, None] * rays


def test_depth_warp_goes_through_the_distortion():
    cam = _camera()
    p1 = np.array([0.0, 0.0, 1000.0])
    p2 = np.array([60.0, -25.0, 1000.0])
    rng = np.random.default_rng(3)
    X = _ground_points(rng, 200, p1, cam)
    uv1 = _cv_project(X, p1, C_NADIR, cam)
    uv2 = _cv_project(X, p2, C_NADIR, cam)
    inside = cam.in_image(uv2, margin_px=2.0)
    w = DepthWarp(_plane_depth(1000.0), (p1, C_NADIR), _plane_depth(1000.0), (p2, C_NADIR), cam)
    got, ok = w.forward(uv1)
    assert ok[inside].mean() > 0.99
    err = np.linalg.norm(got[inside & ok] - uv2[inside & ok], axis=1)
    assert err.max() < 1e-3  # a pinhole-only warp is off by several px at the edges
    back, ok_b = w.backward(uv2[inside])
    np.testing.assert_allclose(back[ok_b], uv1[inside][ok_b], atol=1e-3)


def test_scorer_match_precision_with_distortion():
    """Exact tracks of a distorted camera score 100 % precision and 0 px error (before: pixels off)."""
    cam = _camera()
    rng = np.random.default_rng(4)
    poses = [np.array([0.0, 0.0, 1000.0]), np.array([30.0, 12.0, 1000.0]), np.array([60.0, 24.0, 1000.0])]
    X = _ground_points(rng, 300, poses[0], cam)
    scorer = FrontEndScorer(cam, TruthCaster(None, cam))
    ids = np.arange(len(X))
    for k, p in enumerate(poses):
        uv = _cv_project(X, p, C_NADIR, cam)
        keep = cam.in_image(uv, margin_px=2.0)
        fr = SimpleNamespace(rgb=None, depth_m=_plane_depth(1000.0), cam_pos_e_m=p, C_ec=C_NADIR, K=cam.K,
                             dist_coeffs=cam.dist_coeffs, t_s=float(k))
        scorer.add(fr, ids[keep], uv[keep])
    m = scorer.result().metrics
    assert m["matches"] > 300
    assert m["match_precision"] == 1.0
    assert m["median_match_err_px"] < 1e-3 and m["p95_track_err_px"] < 1e-3


def test_depth_truth_caster_without_a_camera_uses_the_frame_distortion():
    cam = _camera()
    p = np.array([0.0, 0.0, 1000.0])
    X = _ground_points(np.random.default_rng(5), 50, p, cam)
    uv = _cv_project(X, p, C_NADIR, cam)
    fr = SimpleNamespace(depth_m=_plane_depth(1000.0), cam_pos_e_m=p, C_ec=C_NADIR, K=cam.K, dist_coeffs=cam.dist_coeffs)
    pts, hit = TruthCaster(None, None).cast(fr, uv)
    assert hit.all()
    np.testing.assert_allclose(pts, X, atol=1e-3)


def test_scorer_forgets_dead_tracks_with_the_same_scores():
    """A scorer that forgets tracks unseen for more than 3 frames scores every frame as one that
    keeps them all (same rows, same metrics: track count and mean length included) for a front
    end whose tracks die after 2 missed frames, and holds only the live tracks."""
    cam = _camera()
    rng = np.random.default_rng(8)
    n_frames, n_pts = 40, 400
    poses = [np.array([15.0 * k, 6.0 * k, 1000.0]) for k in range(n_frames)]
    X = _ground_points(rng, n_pts, poses[n_frames // 2], cam)
    # each point is seen by a sequence of tracks: a track lives 1-8 frames with gaps of at most
    # 2 frames, then the point gets a new (never reused) id after a gap of 3 or more
    ids = np.full((n_frames, n_pts), -1)
    next_id = 0
    for j in range(n_pts):
        k = int(rng.integers(0, 5))
        while k < n_frames:
            life = int(rng.integers(1, 9))
            for _ in range(life):
                if k >= n_frames:
                    break
                ids[k, j] = next_id
                k += 1 + int(rng.integers(0, 3)) * (rng.random() < 0.2)
            next_id += 1
            k += 3 + int(rng.integers(0, 3))
    rows = {True: [], False: []}
    scorers = {}
    for forget in (True, False):
        sink = SimpleNamespace(append=rows[forget].append)
        sc = FrontEndScorer(cam, TruthCaster(None, cam), sink=sink, forget_after_frames=3 if forget else None)
        for k, p in enumerate(poses):
            uv = _cv_project(X, p, C_NADIR, cam)
            keep = cam.in_image(uv, margin_px=2.0) & (ids[k] >= 0)
            fr = SimpleNamespace(rgb=None, depth_m=_plane_depth(1000.0), cam_pos_e_m=p, C_ec=C_NADIR, K=cam.K,
                                 dist_coeffs=cam.dist_coeffs, t_s=float(k))
            sc.add(fr, ids[k][keep], uv[keep])
        scorers[forget] = sc
    np.testing.assert_array_equal(np.concatenate(rows[True]), np.concatenate(rows[False]))
    m_f, m_k = scorers[True].result().metrics, scorers[False].result().metrics
    assert m_f == m_k and m_f["tracks"] > 1000 and m_f["matches"] > 1000
    assert scorers[True].forgotten > 0.8 * m_f["tracks"] and len(scorers[True].births) < 0.2 * m_f["tracks"]
