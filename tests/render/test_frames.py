"""Rendered frames: Harris corners on the default terrain, few over water, reproducibility, effects.

Harris corners are counted with OpenCV, parameters fixed here: ``cv2.cornerHarris`` on the
8-bit grey image with ``blockSize=3, ksize=3, k=0.04``; a corner is a local maximum of the
response over 5 x 5 pixels above an absolute threshold of 1e-6 (about the response of a
16-grey-level step corner; OpenCV scales 8-bit gradients by 1 / (4 * 3 * 255)). An
absolute threshold is needed: a relative one (``qualityLevel`` of goodFeaturesToTrack)
finds "corners" in the quantisation noise of a uniform water surface.
"""

import numpy as np

from oins.render.renderer import ScenarioRenderer
from oins.terrain.config import TerrainConfig

HARRIS_BLOCK, HARRIS_KSIZE, HARRIS_K, HARRIS_NMS, HARRIS_THRESHOLD = 3, 3, 0.04, 5, 1e-6


def harris_count(rgb):
    import cv2

    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    R = cv2.cornerHarris(grey, HARRIS_BLOCK, HARRIS_KSIZE, HARRIS_K)
    peak = cv2.dilate(R, np.ones((HARRIS_NMS, HARRIS_NMS), np.uint8))
    return int(((R == peak) & (R > HARRIS_THRESHOLD)).sum())


def test_default_terrain_has_300_harris_corners(demo_frame):
    assert demo_frame.rgb.shape == (480, 640, 3)
    n = harris_count(demo_frame.rgb)
    assert n >= 300


def test_water_frame_has_few_corners(demo_scenario, demo_truth_coarse, demo_frame):
    lake = demo_scenario.model_copy(update={"terrain": TerrainConfig(lake_fraction=1.0, texel_m=8.0)})
    r = ScenarioRenderer(lake)
    try:
        f = r.render_time(demo_truth_coarse, 200.0)
    finally:
        r.close()
    assert (f.depth_m > 0).all()  # the lake surface fills the frame
    assert harris_count(f.rgb) < 0.1 * harris_count(demo_frame.rgb)


def test_frames_bit_identical(demo_scenario, demo_truth_coarse):
    # the sensor's noise (drawn per run seed) off: "none here" below
    quiet = demo_scenario.camera.model_copy(update={"sensor": "off"})
    small = demo_scenario.model_copy(update={"terrain": TerrainConfig(texel_m=16.0, mesh_spacing_m=64.0),
                                             "camera": quiet})
    other_ground = small.model_copy(update={"terrain": TerrainConfig(texel_m=16.0, mesh_spacing_m=64.0, seed=8)})
    frames = []
    for sc, seed in ((small, 7), (small, 8), (other_ground, 7)):
        r = ScenarioRenderer(sc, seed=seed)
        try:
            assert r.terrain.seed == (8 if sc is other_ground else demo_scenario.seed)
            frames.append(r.render_time(demo_truth_coarse, 150.25))
        finally:
            r.close()
    # another renderer gives the same bits; the run seed draws sensor noise only (none here), so
    # another run seed sees the same ground
    assert np.array_equal(frames[0].rgb, frames[1].rgb)
    assert np.array_equal(frames[0].depth_m, frames[1].depth_m)
    assert not np.array_equal(frames[0].rgb, frames[2].rgb)  # another [terrain] seed, another terrain


def test_effects_reproducible_and_distorted_camera_consistent(demo_scenario, demo_truth_coarse):
    from oins.render.config import CameraConfig
    from oins.render.pose import world_to_pixel
    from oins.terrain.raycast import TerrainRaycaster

    cam = CameraConfig(width_px=320, height_px=240, noise_sigma_dn=3.0, blur_sigma_px=0.7, jpeg_quality=80,
                       dist_coeffs=[-0.1, 0.02, 0.0, 0.0, 0.0])
    sc = demo_scenario.model_copy(update={"camera": cam, "terrain": TerrainConfig(texel_m=16.0, mesh_spacing_m=64.0)})
    r = ScenarioRenderer(sc)
    try:
        a = r.render_time(demo_truth_coarse, 100.0)
        b = r.render_time(demo_truth_coarse, 100.0)
        c = r.render_time(demo_truth_coarse, 100.5)
        assert np.array_equal(a.rgb, b.rgb)
        assert not np.array_equal(a.rgb, c.rgb)
        # distorted frame: the depth at the (distorted) projection of ray-cast points matches
        rc = TerrainRaycaster(r.terrain)
        rng = np.random.default_rng(2)
        uv = rng.uniform([20, 20], [300, 220], (300, 2))
        pts, hit = rc.cast(a.cam_pos_e_m, a.C_ec, uv, r.camera)
        assert hit.all()
        uv2, depth = world_to_pixel(pts, a.cam_pos_e_m, a.C_ec, r.camera)
        np.testing.assert_allclose(uv2, uv, atol=1e-6)
        ui = np.rint(uv).astype(int)
        d = a.depth_m[ui[:, 1], ui[:, 0]]
        rel = np.abs(d - depth) / depth
        assert np.median(rel) < 2e-3  # nearest-pixel resampling of the depth map
    finally:
        r.close()


def test_tv_channel_1920x1280(demo_scenario, demo_truth_coarse):
    from oins.render.config import CameraConfig
    from oins.terrain.raycast import TerrainRaycaster

    sc = demo_scenario.model_copy(update={"camera": CameraConfig(width_px=1920, height_px=1280),
                                    "terrain": TerrainConfig(texel_m=16.0, mesh_spacing_m=64.0)})
    r = ScenarioRenderer(sc)
    try:
        f = r.render_time(demo_truth_coarse, 120.0)
        rc = TerrainRaycaster(r.terrain)
        uv = np.array([[0.0, 0.0], [1919.0, 1279.0], [959.5, 639.5], [100.0, 1200.0]])
        pts, hit = rc.cast(f.cam_pos_e_m, f.C_ec, uv, r.camera)
    finally:
        r.close()
    assert f.rgb.shape == (1280, 1920, 3) and f.depth_m.shape == (1280, 1920)
    assert abs(np.degrees(r.camera.vfov_rad) - 45.2) < 0.05
    z = (pts - f.cam_pos_e_m) @ f.C_ec[:, 2]
    d = np.array([f.depth_m[0, 0], f.depth_m[1279, 1919], 0.5 * (f.depth_m[639, 959] + f.depth_m[640, 960]),
                  f.depth_m[1200, 100]])
    assert hit.all() and np.abs(d - z).max() / z.min() < 2e-3
