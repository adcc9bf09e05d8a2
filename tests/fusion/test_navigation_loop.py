"""The navigation loop (oins.scenarios.navigation): camera rows and radar-altimeter rows in the
filter, the exact-projection test mode, the radar-altimeter H, the onboard map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oins import earth
from oins.fusion.filter_config import FilterConfig
from oins.fusion.measurements import N_X, Nominal, numerical_jacobian
from oins.fusion.radalt_model import RadarAltimeterRow
from oins.fusion.strapdown import NavState
from oins.rotations import C_nb_from_euler, quat_from_dcm
from oins.scenarios.runner import STAGES, RunContext
from oins.terrain.onboard_map import HeightMapConfig, OnboardHeightMap


def _run(scenario, tmp_path, duration_s, seed=None, skip=("vision",)):
    ctx = RunContext(scenario=scenario, seed=scenario.seed if seed is None else seed, out_dir=tmp_path,
                     duration_s=duration_s)
    tmp_path.mkdir(parents=True, exist_ok=True)
    for name, stage in STAGES:
        if name not in skip:
            stage(ctx)
    return ctx


def test_exact_pixels_with_ideal_sensors_keep_errors_below_a_centimetre(demo_scenario, tmp_path):
    """Test mode: ideal IMU, exact pixels of map points, exact map: camera rows alone (no GNSS,
    no baro) keep every error of the whole demo below 1 cm and 1e-5 rad; any sign or frame
    slip in H or in the landmark initialization would pull the state away."""
    from oins.sensors.imu_config import ImuSection

    sc = demo_scenario.model_copy(update={
        "imu": ImuSection(grade="ideal", vertical="external"),
        "filter": FilterConfig(camera_measurements="exact", seed_initial_errors=False, camera_calibration=False,
                               radar_altimeter=False, pseudorange=False, pseudorange_rate=False, baro=False),
        "height_map": HeightMapConfig(error_sigma_m=0.0),
        "camera": demo_scenario.camera.model_copy(update={"preview_frames": 0}),
    })
    ctx = _run(sc, tmp_path, None, skip=("vision", "render", "radar_altimeter"))
    f = ctx.metrics["filter"]
    assert f["epochs"] >= 290
    assert f["horizontal_error_m"]["max"] < 0.01 and f["vertical_error_m"]["max"] < 0.01
    assert math.radians(f["attitude_error_deg"]["max"]) < 1e-5
    assert f["rows"]["cam"]["used"] > 60 * f["epochs"]  # two frames an epoch, 15+ landmarks in each
    assert f["camera"]["landmarks_started"] > 24  # landmarks were handed over along the route


def _nominal():
    C = C_nb_from_euler(0.08, -0.05, 1.1)
    nav = NavState(math.radians(45.02), math.radians(45.01), 4000.0, np.array([20.0, 25.0, 0.0]), quat_from_dcm(C))
    return Nominal(nav, earth.WGS84, radalt_bias_m=3.0)


def test_radar_altimeter_row_matches_finite_differences_and_slope():
    nom = _nominal()
    r_e, _, C_en = nom.ecef()
    # map nodes on a plane sloping 10 % up to the east, 3600 m below, 90 m apart
    E, N = np.meshgrid(np.arange(-2000, 2001, 90.0), np.arange(-2000, 2001, 90.0))
    U = -3600.0 + 0.1 * E
    nodes = r_e + np.column_stack([E.ravel(), N.ravel(), U.ravel()]) @ C_en.T
    row = RadarAltimeterRow(3590.0, nodes, math.radians(20.0), 8.0)
    res, H, R = row(nom)
    np.testing.assert_allclose(res, row.predict(nom) - row.z)
    Hn = numerical_jacobian(row, nom)
    np.testing.assert_allclose(H, Hn, atol=2e-3)
    assert H[0, nom.block("radalt")] == 1.0
    # over the slope the first return is the perpendicular distance, not the height above ground
    expected = 3600.0 / math.sqrt(1 + 0.1**2) + 3.0
    assert abs(row.predict(nom)[0] - expected) < 1.0


def _wavy_nodes(nom, spacing_m=30.0, half_m=2600.0):
    r_e, _, C_en = nom.ecef()
    E, N = np.meshgrid(np.arange(-half_m, half_m + 1, spacing_m), np.arange(-half_m, half_m + 1, spacing_m))
    U = -3600.0 + 40.0 * np.sin(2 * np.pi * E / 900.0) + 25.0 * np.cos(2 * np.pi * N / 650.0) + 0.05 * N
    return r_e + np.column_stack([E.ravel(), N.ravel(), U.ravel()]) @ C_en.T


def test_radar_altimeter_row_is_first_order_for_a_small_position_uncertainty():
    nom = _nominal()
    nodes = _wavy_nodes(nom)
    first = RadarAltimeterRow(3590.0, nodes, math.radians(20.0), 8.0)
    stat = RadarAltimeterRow(3590.0, nodes, math.radians(20.0), 8.0, P_en_m2=np.diag([0.3**2, 0.2**2]))
    y1, H1, R1 = first(nom)
    y2, H2, R2 = stat(nom)
    np.testing.assert_allclose(H2, H1, atol=1e-3)
    np.testing.assert_allclose(y2, y1, atol=0.02)
    assert R2[0, 0] - R1[0, 0] < 0.01


def test_radar_altimeter_row_over_a_wide_uncertainty_matches_monte_carlo_moments():
    """With a horizontal sigma of a few hundred metres over terrain waving at 5-6 sigmas, the
    statistically linearized row must say what the terrain says: the mean, slope and residual
    scatter of the true ranges at 4000 positions drawn from P. The 7 x 7 quadrature of a
    minimum over the beam is not exact: its scatter may be larger than the draws' (safe), by
    at most 1.6x, never smaller than 0.8x (Monte Carlo error about 3 %)."""
    nom = _nominal()
    nodes = _wavy_nodes(nom)
    P = np.array([[160.0**2, 3000.0], [3000.0, 110.0**2]])
    # a narrow beam (4 degrees: a footprint 500 m across) sees the waves; a wide one smooths them
    row = RadarAltimeterRow(3590.0, nodes, math.radians(4.0), 8.0, P_en_m2=P)
    y, H, R = row(nom)
    rng = np.random.default_rng(11)
    dx = rng.multivariate_normal(np.zeros(2), P, size=4000)
    z = np.concatenate([row._ranges_at(nom, dx[i:i + 250]) for i in range(0, len(dx), 250)])
    zbar, h = z.mean(), np.linalg.solve(P, ((z - z.mean())[:, None] * dx).mean(axis=0))
    var_res = np.var(z - zbar - dx @ h)
    assert var_res > 200.0  # the terrain within P is far from a plane: the first-order row's R is 64
    assert 0.8 * var_res < R[0, 0] - 64.0 < 1.6 * var_res
    assert abs(y[0] + row.z[0] - 3.0 - zbar) < 0.25 * math.sqrt(R[0, 0])  # bias 3 m of 23 m
    np.testing.assert_allclose(H[0, :2], h, atol=0.01)


def test_onboard_map_error_statistics_and_determinism(demo_scenario):
    from oins.terrain.tiles import TerrainModel

    terrain = TerrainModel.from_scenario(demo_scenario)
    cfg = HeightMapConfig(spacing_m=90.0, error_sigma_m=5.0, error_correlation_m=1000.0)
    hm = OnboardHeightMap.for_terrain(terrain, cfg)
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-5e4, 5e4, 4000), rng.uniform(-5e4, 5e4, 4000)
    e = hm.error_m(x, y)
    # 4000 points about 1.5 correlation lengths apart on average: sample sigma within 10 %
    assert abs(np.std(e) - 5.0) < 0.5 and abs(np.mean(e)) < 0.5
    # the same map whatever the order of the queries
    xs, ys = rng.uniform(-3000, 3000, 50), rng.uniform(-3000, 3000, 50)  # four map blocks
    h1 = hm.height_plane_m(xs, ys)
    hm2 = OnboardHeightMap.for_terrain(terrain, cfg)
    h2 = hm2.height_plane_m(xs[::-1], ys[::-1])[::-1]
    np.testing.assert_array_equal(h1, h2)
    # map = terrain + error at the nodes
    i, j = np.array([3, -7]), np.array([11, 2])
    np.testing.assert_allclose(hm.node_heights(i, j), terrain.height_m(i * 90.0, j * 90.0) + hm.error_m(i * 90.0, j * 90.0))


def test_camera_aided_coast_is_consistent_over_seeds(demo_scenario, tmp_path):
    """Exact-mode pixels with 0.5 px white noise (the filter's own pixel sigma), tactical IMU,
    GNSS lost from 60 s to 150 s: the camera carries the navigation, and the 9-dof NEES at the
    end of the outage summed over 6 seeds follows chi2(54) if the landmark cross-covariances
    are right. Bounds are the 0.05 % and 99.95 % quantiles (failure probability 1e-3 for a
    consistent filter); without the cross-covariance ("known" points) the filter is far outside.
    """
    from scipy import stats

    from oins.sensors.gnss.config import GnssJammingFault

    jam = GnssJammingFault(kind="gnss_jamming", start_s=60.0, end_s=150.0, js_start_db=70.0, js_end_db=70.0)
    sc = demo_scenario.model_copy(update={
        "filter": FilterConfig(camera_measurements="exact", exact_pixel_noise_px=0.5, pixel_sigma_px=0.5,
                               map_sigma_m=0.5, radar_altimeter=False, camera_calibration=False),
        "height_map": HeightMapConfig(error_sigma_m=0.0),
        "faults": [jam],
        "camera": demo_scenario.camera.model_copy(update={"preview_frames": 0}),
    })
    end_nees, h_end, fi_end = [], [], []
    for seed in range(6):
        ctx = _run(sc, tmp_path / str(seed), 150.0, seed=seed, skip=("vision", "render", "radar_altimeter"))
        f = ctx.metrics["filter"]
        seg = f["segments"][-1]
        assert seg["t_end_s"] >= 149.0
        res = ctx.products["filter"]
        from oins.fusion.filter_stage import run_scenario_filter  # noqa: F401  (documented entry point)
        k = len(res.solution.t_s) - 1
        nav = np.genfromtxt(tmp_path / str(seed) / "nav.csv", delimiter=",", names=True)
        end_nees.append(float(nav["nees"][k]))
        h_end.append(seg["horizontal_error_final_m"])
        fi_end.append(ctx.metrics["free_inertial"]["horizontal_error_final_m"])
    total = float(np.sum(end_nees))
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], 9 * len(end_nees))
    assert lo < total < hi, (end_nees, lo, hi)
    # the camera carries the navigation: far better than free inertial over the same flights
    assert np.median(h_end) < 0.2 * np.median(fi_end), (h_end, fi_end)


def test_camera_calibration_states_estimate_the_true_errors(demo_scenario, tmp_path):
    """The renderer's (true) camera differs from the nominal one the estimator uses: focal
    length +3000 ppm, principal point (2, -1.5) px, boresight (0.05, -0.03, 0.1) deg. With GNSS
    and exact pixels (0.3 px noise), after 150 s every calibration state lies within 3.5 of its
    own sigma of the truth (6 checks, failure probability < 3e-3 for a consistent filter) and
    the focal length and principal point are learned (sigma well below the prior's 5 px)."""
    cam = demo_scenario.camera.model_copy(update={"preview_frames": 0, "focal_error_ppm": 3000.0,
                                                  "principal_point_error_px": [2.0, -1.5],
                                                  "boresight_error_deg": [0.05, -0.03, 0.1]})
    sc = demo_scenario.model_copy(update={
        "filter": FilterConfig(camera_measurements="exact", exact_pixel_noise_px=0.3, pixel_sigma_px=0.3,
                               map_sigma_m=0.5, radar_altimeter=False),
        "height_map": HeightMapConfig(error_sigma_m=0.0), "camera": cam})
    ctx = _run(sc, tmp_path, 150.0, skip=("vision", "render", "radar_altimeter"))
    res = ctx.products["filter"]
    est, sig = res.calib[-1, :6], res.calib[-1, 6:]
    from oins.render.camera import PinholeCamera

    nom, true = PinholeCamera.from_config(cam), PinholeCamera.true_from_config(cam)
    truth = np.concatenate([[true.K[0, 0] - nom.K[0, 0], true.K[0, 2] - nom.K[0, 2], true.K[1, 2] - nom.K[1, 2]],
                            np.radians(cam.boresight_error_deg)])
    z = (est - truth) / sig
    assert np.all(np.abs(z) < 3.5), (est, truth, sig)
    assert np.all(sig[:3] < 1.0), sig


def test_rendered_closed_loop_carries_the_navigation_through_an_outage(tmp_path):
    """End to end (tier 6): rendered frames, Harris tracks steered by the filter, camera and
    radar-altimeter rows; GNSS lost from 30 s to 90 s. The horizontal error at the end of the
    outage is inside the filter's own 99.9 % ellipse (chi2(2): 13.8) and well below free
    inertial's; the front end matched with > 95 % precision; nothing read the depth buffer
    (the frames were rendered without it)."""
    from oins.scenarios.runner import fly
    from oins.scenarios.schema import load_scenario

    sc = load_scenario("demo-outage", overrides=["faults.0.start_s=30.0", "faults.0.end_s=90.0",
                                                 "camera.preview_frames=0"])
    m = fly(sc, tmp_path / "run", duration_s=90.0)
    f = m["filter"]
    assert f["rows"]["cam"]["used"] > 2000 and f["rows"]["radalt"]["used"] > 50
    assert m["vision"]["match_precision"] > 0.95 and m["vision"]["prediction"] == "filter (closed loop)"
    nav = np.genfromtxt(tmp_path / "run" / "nav.csv", delimiter=",", names=True)
    k = int(np.searchsorted(nav["t_s"], 89.5))
    assert nav["n_pr"][k] == 0 and nav["n_cam"][k] > 0
    P = np.diag([nav["sigma_e_m"][k] ** 2, nav["sigma_n_m"][k] ** 2])
    e = np.array([nav["err_e_m"][k], nav["err_n_m"][k]])
    assert e @ np.linalg.solve(P, e) < 13.8
    assert np.hypot(*e) < 0.3 * m["free_inertial"]["horizontal_error_final_m"]


def test_radar_altimeter_error_is_correlated_over_a_distance_flown():
    """With radalt_bias_correlation_m the map-error state's correlation time is that over the
    filter's ground speed (radalt_bias_tau_s by default); propagated, its variance tends to
    radalt_bias_sigma_m^2 whatever the speed (a stationary Gauss-Markov process)."""
    from oins.fusion.filter import ErrorStateFilter
    from oins.fusion.radalt_model import RadarAltimeterAiding

    class _Data:
        t_s, range_m, valid = np.arange(10.0), np.full(10, 4000.0), np.ones(10, bool)

    cfg = FilterConfig(radalt_bias_correlation_m=1000.0)
    gm = RadarAltimeterAiding(_Data(), None, cfg).blocks()["radalt_gm"]
    assert gm[0] == cfg.radalt_bias_sigma_m and gm[1](30.0) == pytest.approx(1000.0 / 30.0)
    assert RadarAltimeterAiding(_Data(), None, FilterConfig()).blocks()["radalt_gm"][1] == 120.0
    C = C_nb_from_euler(0.0, 0.0, 0.3)
    for speed in (5.0, 30.0, 80.0):
        nav = NavState(math.radians(45.0), math.radians(45.0), 4000.0, np.array([speed, 0.0, 0.0]), quat_from_dcm(C))
        nom = Nominal(nav, earth.WGS84, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, radalt_bias_m=0.0)
        P0 = np.eye(N_X + 1) * 1e-6
        P0[N_X, N_X] = 0.0
        f = ErrorStateFilter(nom, P0, np.eye(12) * 1e-12, (1e-2, 1e-4), 1e-6, 1e-2)
        f.radalt_gm = gm
        assert f.radalt_tau_s() == pytest.approx(cfg.radalt_bias_correlation_m / speed)
        ra = N_X  # the radalt state follows the core states here (no satellites, no wave slots)
        f.P[ra, ra] = 0.0
        f.propagate(nav, np.array([0.0, 0.0, -9.8]), np.zeros(3), f.radalt_tau_s())  # one correlation time
        assert f.P[ra, ra] == pytest.approx(cfg.radalt_bias_sigma_m**2 * (1 - math.exp(-2.0)), rel=1e-3)
