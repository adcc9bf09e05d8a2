"""Camera rows (oins.fusion.camera_model): analytic H against finite differences of the
nonlinear projection with lens distortion, lever arm, boresight and calibration states;
landmark initialization on the map and its covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oins import earth
from oins.fusion import error_model as em
from oins.fusion.camera_model import CameraRows, NominalCamera, initialize_landmark, intersect_map
from oins.fusion.map_field import CorrectedMap, MapErrorGrid
from oins.fusion.measurements import N_X, Nominal, apply_error, numerical_jacobian
from oins.fusion.strapdown import NavState
from oins.rotations import C_BC_NADIR, C_nb_from_euler, quat_from_dcm
from scipy.spatial.transform import Rotation


def _camera(distortion=True):
    K = np.array([[512.0, 0.0, 319.5], [0.0, 512.0, 239.5], [0.0, 0.0, 1.0]])
    dist = [-0.08, 0.01, 1e-3, -5e-4, 0.002] if distortion else [0.0] * 5
    C_bc = C_BC_NADIR @ Rotation.from_rotvec([0.01, -0.02, 0.03]).as_matrix()
    return NominalCamera(K, dist, C_bc, [0.3, 1.2, -0.4], 640, 480)


class FlatMap:
    """A plane z = h0 + sE * E + sN * N in the local ENU frame at (lat0, lon0) (for tests)."""

    def __init__(self, lat0, lon0, h0, sE=0.0, sN=0.0, ell=earth.WGS84):
        self.lat0, self.lon0, self.h0, self.sE, self.sN, self.ell = lat0, lon0, h0, sE, sN, ell
        self.m, self.n = earth.radii_of_curvature(lat0, ell)

    def height_m(self, lat, lon):
        E = (np.asarray(lon) - self.lon0) * self.n * math.cos(self.lat0)
        N = (np.asarray(lat) - self.lat0) * self.m
        return self.h0 + self.sE * E + self.sN * N


def _nominal(n_landmarks=5, calib=True, seed=3, map_bias=False):
    """A nominal with landmarks on a flat sloped map (and, with ``map_bias``, the 4 map-error
    nodes of the first landmark's cell on a 2-km lattice anchored 700 m west, 300 m south)."""
    C = C_nb_from_euler(0.1, 0.05, 0.7)
    nav = NavState(math.radians(45.2), math.radians(45.3), 4000.0, np.array([20.0, 25.0, 3.0]), quat_from_dcm(C))
    nom = Nominal(nav, earth.WGS84, sat_bias_m=np.zeros(4), map_bias_m=np.zeros(4) if map_bias else None,
                  cam_intr_px=np.array([1.5, -2.0, 0.7]) if calib else None,
                  cam_R=Rotation.from_rotvec([1e-3, -2e-3, 5e-4]).as_matrix() if calib else None,
                  landmark_e_m=np.zeros((n_landmarks, 3)))
    cam = _camera()
    rng = np.random.default_rng(seed)
    uv = np.column_stack([rng.uniform(20, 620, n_landmarks), rng.uniform(20, 460, n_landmarks)])
    terrain = FlatMap(nav.lat_rad, nav.lon_rad, 300.0, 0.05, -0.1)
    X, ok = intersect_map(cam, nom, uv, terrain)
    assert ok.all()
    nom.landmark_e_m[:] = X
    if map_bias:
        m_m, n_m = earth.radii_of_curvature(nav.lat_rad, earth.WGS84)
        grid = MapErrorGrid(nav.lat_rad - 300.0 / m_m, nav.lon_rad - 700.0 / (n_m * math.cos(nav.lat_rad)), 2000.0,
                            earth.WGS84)
        lat, lon, _ = earth.ecef_to_geodetic(*X[0], earth.WGS84)
        ij, w = grid.corners(lat, lon)
        nom.map_node = ij[0].copy()
        nom.grid, nom.weights = grid, w[0]  # test-only attributes
    return nom, cam, uv, terrain


def test_camera_rows_match_finite_differences():
    nom, cam, uv, _ = _nominal()
    slots = np.array([0, 2, 3, 4])
    rows = CameraRows(cam, slots, uv[slots] + 0.3, 0.5)
    res, H, R = rows(nom)
    assert H.shape == (8, nom.n_states) and R.shape == (8, 8)
    np.testing.assert_allclose(res, rows.predict(nom) - rows.z, atol=1e-9)
    Hn = numerical_jacobian(rows, nom)
    scale = np.abs(H).max(axis=0) + 1e-12
    # every column, position (with the small frame-rotation term), attitude, calibration, landmarks
    np.testing.assert_allclose(H / scale, Hn / scale, atol=2e-6)
    assert np.abs(H[:, nom.block("calib")]).max() > 0.1
    assert not H[:, nom.landmark_cols([1])[0]].any()  # slot 1 is not measured
    # the frame-rotation term of the position columns is not negligible against round-off
    assert np.abs(H[:, em.IE]).max() > 1e-3


def test_intersection_lands_on_ray_and_map():
    nom, cam, uv, terrain = _nominal()
    uv_back, z = cam.project_points(nom, nom.landmark_e_m)
    np.testing.assert_allclose(uv_back, uv, atol=1e-6)
    lat, lon, h = earth.ecef_to_geodetic(*nom.landmark_e_m.T, nom.ellipsoid)
    np.testing.assert_allclose(h, terrain.height_m(lat, lon), atol=0.06)


@pytest.mark.parametrize("map_bias", [False, True])
def test_landmark_initialization_covariance_matches_monte_carlo(map_bias):
    """The init covariance (G_x P G_x^T + pixel + map terms) equals the scatter of landmarks
    initialized from sampled nav errors, pixel noise and map errors (flat sloped map); with a
    map-error state, its error shifts the corrected map the landmark is started on, and the
    cross-covariance to it comes out of the same scatter."""
    nom, cam, uv, terrain = _nominal(n_landmarks=1, calib=False, map_bias=map_bias)
    n = nom.n_states
    k = N_X + 4 + 4 * int(map_bias)  # core, 4 satellites, the 4 map nodes
    sig = np.zeros(n)
    sig[[em.IE, em.IN, em.IH]] = [5.0, 8.0, 3.0]
    sig[em.IPHI] = [2e-4, 3e-4, 1e-3]
    if map_bias:
        sig[nom.block("map")] = 6.0
        weights = nom.weights
        assert np.all(weights > 0.1), weights  # the point lies well inside its cell: every node counts
    P = np.diag(sig**2)
    P[em.IE, em.IPHI.start + 1] = P[em.IPHI.start + 1, em.IE] = 0.5 * 5.0 * 3e-4
    act = np.arange(n)
    sigma_px, sigma_h = 0.5, 4.0
    terms = (np.arange(nom.n_states)[nom.block("map")], nom.weights) if map_bias else None
    initialize_landmark(P, nom, cam, 0, uv[0], act, (terrain.sE, terrain.sN), sigma_px, sigma_h, map_terms=terms)
    cols = nom.landmark_cols([0])[0]
    rng = np.random.default_rng(11)
    P0 = P.copy()
    P0[cols, :] = 0.0
    P0[:, cols] = 0.0
    Lc = np.linalg.cholesky(P0[np.ix_(act[:k], act[:k])] + 1e-30 * np.eye(k))
    samples, xs = [], []
    true = nom  # the nominal plays the truth; the "computed" states are perturbed
    X_true = true.landmark_e_m[0].copy()
    for _ in range(2000):
        dx = np.zeros(n)
        dx[:k] = Lc @ rng.standard_normal(k)
        comp = apply_error(true, dx)
        # the measured pixel of the true point, with noise; the map with an error of its own,
        # then corrected by the computed common error (the true one is 0: the map less it is the truth)
        uv_true, _ = cam.project_points(true, X_true[None])
        uv_m = uv_true[0] + sigma_px * rng.standard_normal(2)
        err_h = sigma_h * rng.standard_normal()
        mp = FlatMap(terrain.lat0, terrain.lon0, terrain.h0 + err_h, terrain.sE, terrain.sN)
        if map_bias:
            mp = CorrectedMap(mp, comp, nom.grid)
        X, ok = intersect_map(cam, comp, uv_m[None], mp)
        assert ok.all()
        samples.append(X[0] - X_true)
        xs.append(dx[:k])
    e = np.array(samples)
    C_mc = np.cov(e.T)
    C_pred = P[np.ix_(cols, cols)]
    # sample covariance of 2000 draws: each entry within ~5 standard errors
    tol = 5 * np.sqrt((np.outer(np.diag(C_pred), np.diag(C_pred)) + C_pred**2) / len(e))
    assert np.all(np.abs(C_mc - C_pred) < tol), (C_mc, C_pred)
    cross_mc = (e - e.mean(0)).T @ (np.array(xs) - np.array(xs).mean(0)) / (len(e) - 1)
    cross_pred = P[np.ix_(cols, act[:k])]
    tol_x = 5 * np.sqrt(np.outer(np.diag(C_pred), np.diag(P0)[:k]) / len(e)) + 1e-9
    assert np.all(np.abs(cross_mc - cross_pred) < tol_x)
    if map_bias:  # the common error moves the start: a cross-covariance of metres squared
        assert np.abs(cross_pred[:, -4:]).max() > 5.0


def test_map_intersection_converges_in_few_lookups(demo_scenario):
    """intersect_map: 200 rays of a tilted camera over the demo's onboard map all meet the map
    to 1e-4 m, in at most 8 map lookups (the flat-ground fixed point took 13 and left 12 % of
    these rays unconverged: its rate is the slope times the tangent of incidence)."""
    from oins import earth
    from oins.fusion.camera_model import NominalCamera, intersect_map
    from oins.fusion.measurements import Nominal
    from oins.fusion.strapdown import NavState
    from oins.render.camera import PinholeCamera
    from oins.rotations import C_nb_from_euler, quat_from_dcm
    from oins.terrain.onboard_map import OnboardHeightMap
    from oins.terrain.tiles import TerrainModel

    tm = TerrainModel.from_scenario(demo_scenario)
    hm = OnboardHeightMap.for_terrain(tm, demo_scenario.height_map)
    cam = NominalCamera.from_camera(PinholeCamera.from_config(demo_scenario.camera))
    lat, lon = tm.plane_to_geodetic(np.array([1000.0]), np.array([2000.0]))
    nav = NavState(float(lat[0]), float(lon[0]), 4000.0, np.array([30.0, 20.0, 0.0]),
                   quat_from_dcm(C_nb_from_euler(0.1, 0.05, 0.7)))
    nom = Nominal(nav, earth.WGS84)
    rng = np.random.default_rng(0)
    uv = np.column_stack([rng.uniform(20, 620, 200), rng.uniform(20, 460, 200)])
    calls = []
    height = hm.height_m
    hm.height_m = lambda la, lo: calls.append(1) or height(la, lo)
    X, ok = intersect_map(cam, nom, uv, hm, tol_m=1e-4)
    assert ok.all() and len(calls) <= 8
    la, lo, h = earth.ecef_to_geodetic(X[:, 0], X[:, 1], X[:, 2], earth.WGS84)
    assert np.max(np.abs(h - height(la, lo))) < 1e-4
