"""Geometry against truth: projection, N-view triangulation, height-map intersection, resection."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from oins.errors import ValidationError
from oins.rotations import C_BC_NADIR, C_nb_from_euler, skew
from oins.vision import geometry as g

W, H = 640, 480
F_PX = (W / 2) / np.tan(np.radians(32.0))  # 64 deg horizontal field of view
K = np.array([[F_PX, 0, (W - 1) / 2], [0, F_PX, (H - 1) / 2], [0, 0, 1.0]])
ALT = 4000.0
V_MPS = 110 / 3.6


def _C_nc(roll_deg=0.0, pitch_deg=0.0, heading_deg=0.0):
    return C_nb_from_euler(np.radians(roll_deg), np.radians(pitch_deg), np.radians(heading_deg)) @ C_BC_NADIR


def _ground_points(rng, n, cam_pos, C_nc, margin=20):
    """Points on a hilly surface (+-150 m) seen at random pixels of the camera."""
    uv = rng.uniform([margin, margin], [W - margin, H - margin], (n, 2))
    rays = g.rays_camera(uv, K) @ C_nc.T
    pts, hit = g.intersect_height_map(cam_pos, rays, _hills, -200.0, 200.0)
    assert hit.all()
    return pts


def _hills(x, y):
    return 150.0 * np.sin(x / 900.0) * np.cos(y / 1300.0)


def test_projection_closed_form():
    C = _C_nc()
    cam = np.array([10.0, 20.0, ALT])
    # a point 4000 m below, 100 m east and 50 m north: image x = east, image y = south (C_BC_NADIR)
    uv, depth = g.project(np.array([[110.0, 70.0, 0.0]]), cam, C, K)
    np.testing.assert_allclose(depth, [ALT])
    np.testing.assert_allclose(uv[0], [K[0, 2] + F_PX * 100 / ALT, K[1, 2] - F_PX * 50 / ALT])
    r = g.rays_camera(uv, K) @ C.T
    np.testing.assert_allclose(r[0], np.array([100.0, 50.0, -ALT]) / np.linalg.norm([100, 50, ALT]))


def test_triangulation_is_exact_without_noise():
    rng = np.random.default_rng(1)
    cams = np.array([[0, 0, ALT], [0, V_MPS, ALT + 1.0], [5.0, 2 * V_MPS, ALT]])
    Cs = np.stack([_C_nc(1, -1, 0), _C_nc(0, 0, 2), _C_nc(-2, 1, 1)])
    X = _ground_points(rng, 50, cams[0], Cs[0], margin=60)
    uv = np.stack([g.project(X, c, C, K)[0] for c, C in zip(cams, Cs)], axis=1)
    tri = g.triangulate(uv, cams, Cs, K, sigma_px=0.5)
    assert tri.ok.all()
    np.testing.assert_allclose(tri.points_w, X, atol=1e-6)
    # ECEF-sized coordinates do not lose precision
    off = np.array([4.5e6, 3.2e6, 4.4e6])
    tri = g.triangulate(uv, cams + off, Cs, K)
    np.testing.assert_allclose(tri.points_w - off, X, atol=1e-4)


def _nees(err, cov):
    return np.einsum("pi,pij,pj->p", err, np.linalg.inv(cov), err)


def test_two_frames_one_second_apart_within_predicted_error():
    """4000 m, 110 km/h, 1 s baseline (30.6 m): errors consistent with the predicted covariance."""
    rng = np.random.default_rng(7)
    sigma = 0.3
    cams = np.array([[0, 0, ALT], [0, V_MPS, ALT]])
    Cs = np.stack([_C_nc(), _C_nc()])
    X = _ground_points(rng, 2000, cams[0], Cs[0], margin=60)
    uv = np.stack([g.project(X, c, C, K)[0] for c, C in zip(cams, Cs)], axis=1)
    noisy = uv + rng.normal(0, sigma, uv.shape)
    tri = g.triangulate(noisy, cams, Cs, K, sigma_px=sigma)
    ok = tri.ok
    assert ok.mean() > 0.99
    err = tri.points_w[ok] - X[ok]
    nees = _nees(err, tri.cov_w[ok])
    # chi-square with 3 dof: mean 3; 99 % quantile 11.3
    assert 2.7 < nees.mean() < 3.4
    assert np.mean(nees < stats.chi2.ppf(0.99, 3)) > 0.975
    # the depth error is the classic Z^2 sigma / (f B): hundreds of metres at this baseline
    depth_sigma = np.sqrt(tri.cov_w[ok][:, 2, 2])
    Z = ALT - X[ok, 2]
    np.testing.assert_allclose(np.median(depth_sigma / (Z**2 * sigma * np.sqrt(2) / (F_PX * V_MPS))), 1.0, atol=0.15)


def test_more_views_shrink_the_error():
    rng = np.random.default_rng(8)
    X = _ground_points(rng, 300, np.array([0, 0, ALT]), _C_nc(), margin=120)
    out = {}
    for n in (2, 5):
        cams = np.array([[0, k * V_MPS, ALT] for k in range(n)])
        Cs = np.stack([_C_nc()] * n)
        uv = np.stack([g.project(X, c, C, K)[0] for c, C in zip(cams, Cs)], axis=1)
        tri = g.triangulate(uv + rng.normal(0, 0.3, uv.shape), cams, Cs, K, sigma_px=0.3)
        out[n] = np.sqrt(np.median(tri.cov_w[:, 2, 2]))
        if n == 5:  # 2 views: tested above with more points
            nees = _nees(tri.points_w - X, tri.cov_w)
            lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * len(nees)) / len(nees)
            assert lo < nees.mean() < hi
    assert out[5] < out[2] / 3


def test_triangulation_needs_two_views():
    with pytest.raises(ValidationError):
        g.triangulate(np.zeros((3, 1, 2)), np.zeros((1, 3)), np.eye(3)[None], K)


def test_single_view_height_map_intersection_recovers_the_point():
    rng = np.random.default_rng(2)
    cam = np.array([30.0, -40.0, ALT])
    C = _C_nc(10, -5, 33)  # banked and pitched: oblique rays
    truth = _ground_points(rng, 500, cam, C)
    np.testing.assert_allclose(truth[:, 2], _hills(truth[:, 0], truth[:, 1]), atol=2e-3)
    uv, _ = g.project(truth, cam, C, K)
    pts, hit = g.intersect_height_map(cam, g.rays_camera(uv, K) @ C.T, _hills, -200, 200)
    assert hit.all()
    np.testing.assert_allclose(pts, truth, atol=1e-2)
    # a ray pointing up misses
    pts, hit = g.intersect_height_map(cam, np.array([[0, 0, 1.0]]), _hills, -200, 200)
    assert not hit[0] and np.isnan(pts).all()


def test_height_map_first_hit_is_the_ridge_not_the_valley():
    def ridge(x, y):
        return np.where(np.abs(x - 1000) < 50, 500.0, 0.0)

    cam = np.array([0.0, 0.0, 1000.0])
    ray = np.array([[1000.0, 0.0, -700.0]])  # passes the ridge top (x in [950, 1050]) at z ~ 300..335
    pts, hit = g.intersect_height_map(cam, ray, ridge, 0.0, 500.0, n_steps=200)
    assert hit[0] and 940 < pts[0, 0] < 960 and pts[0, 2] > 300


def _pose_error(res, cam_true, C_true):
    dphi_skew = C_true @ res.C_wc.T - np.eye(3)  # C_true = (I + [phi x]) C_est
    phi = np.array([dphi_skew[2, 1], dphi_skew[0, 2], dphi_skew[1, 0]])
    return np.concatenate([phi, cam_true - res.cam_pos_w])


def test_resection_from_six_points_within_predicted_covariance():
    rng = np.random.default_rng(11)
    cam = np.array([120.0, -60.0, ALT + 15.0])
    C = _C_nc(3, -2, 40)
    sigma = 0.5
    nees = []
    for _ in range(200):
        X = _ground_points(rng, 6, cam, C)
        uv, _ = g.project(X, cam, C, K)
        res = g.resect(X, uv + rng.normal(0, sigma, uv.shape), K, sigma_px=sigma, ransac=False)
        e = _pose_error(res, cam, C)
        nees.append(e @ np.linalg.solve(res.cov, e))
    nees = np.array(nees)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 6 * len(nees)) / len(nees)
    assert lo < nees.mean() < hi, nees.mean()


def test_resection_exact_with_three_points_and_rejects_outliers():
    rng = np.random.default_rng(12)
    cam = np.array([0.0, 0.0, ALT])
    C = _C_nc(2, 1, 200)
    X = _ground_points(rng, 3, cam, C, margin=80)
    uv, _ = g.project(X, cam, C, K)
    res = g.resect(X, uv, K, ransac=False)
    # three points have up to 4 solutions; SQPnP returns the one the data fit exactly
    assert np.abs(res.residual_px).max() < 1e-6
    X = _ground_points(rng, 30, cam, C)
    uv, _ = g.project(X, cam, C, K)
    uv[:5] += 40.0
    res = g.resect(X, uv, K, sigma_px=0.1)
    assert not res.inliers[:5].any() and res.inliers[5:].all()
    np.testing.assert_allclose(res.cam_pos_w, cam, atol=1e-3)
    np.testing.assert_allclose(res.C_wc, C, atol=1e-8)
    with pytest.raises(ValidationError):
        g.resect(X[:2], uv[:2], K)


def test_pose_jacobian_matches_finite_differences():
    rng = np.random.default_rng(5)
    cam = np.array([1.0, 2.0, ALT])
    C = _C_nc(4, 3, 70)
    X = _ground_points(rng, 5, cam, C)
    J = g._pose_jacobian(X, cam, C, K)
    eps = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        Cp = (np.eye(3) + skew(d[:3])) @ C
        Cm = (np.eye(3) - skew(d[:3])) @ C
        num = (g.project(X, cam + d[3:], Cp, K)[0] - g.project(X, cam - d[3:], Cm, K)[0]) / (2 * eps)
        np.testing.assert_allclose(J[:, :, k], num, rtol=1e-4, atol=1e-6)
