"""Pinhole camera: closed forms, field of view, distortion round trip, pose from truth."""

import math

import numpy as np
import pytest

from oins import earth
from oins.render.camera import PinholeCamera
from oins.render.config import CameraConfig
from oins.render.pose import camera_pose, world_to_pixel
from oins.rotations import C_BC_NADIR, C_nb_from_euler


def test_intrinsics_keep_horizontal_fov():
    cam = PinholeCamera()  # 640 x 480, 64 deg
    fx = 320.0 / math.tan(math.radians(32.0))
    assert cam.K[0, 0] == pytest.approx(fx) and cam.K[1, 1] == pytest.approx(fx)
    assert cam.K[0, 2] == 319.5 and cam.K[1, 2] == 239.5
    assert math.degrees(cam.hfov_rad) == pytest.approx(64.0)
    assert math.degrees(cam.vfov_rad) == pytest.approx(2 * math.degrees(math.atan(0.75 * math.tan(math.radians(32)))))
    tv = PinholeCamera.from_fov(1920, 1280, 64.0)
    assert math.degrees(tv.vfov_rad) == pytest.approx(45.2, abs=0.05)


def test_project_known_point():
    cam = PinholeCamera()
    uv, z = cam.project(np.array([[100.0, -50.0, 4000.0], [0.0, 0.0, -1.0]]))
    fx = cam.K[0, 0]
    assert uv[0, 0] == pytest.approx(319.5 + fx * 100 / 4000)
    assert uv[0, 1] == pytest.approx(239.5 - fx * 50 / 4000)
    assert z[0] == 4000.0
    assert np.isnan(uv[1]).all() and z[1] < 0


def test_distortion_round_trip():
    cam = PinholeCamera(dist_coeffs=[-0.12, 0.03, 1e-3, -5e-4, 0.0])
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-0.5, 0.5, (200, 2)), np.ones(200)]) * rng.uniform(100, 5000, (200, 1))
    uv, _ = cam.project(p)
    rays = cam.pixel_rays(uv)
    np.testing.assert_allclose(rays[:, :2], p[:, :2] / p[:, 2:], atol=1e-9)


def test_from_config_mount():
    cfg = CameraConfig(width_px=320, height_px=240, hfov_deg=50.0, lever_arm_b_m=[0.1, 1.0, -0.5],
                       boresight_deg=[0.0, 0.0, 0.0])
    cam = PinholeCamera.from_config(cfg)
    assert cam.width_px == 320 and math.degrees(cam.hfov_rad) == pytest.approx(50.0)
    np.testing.assert_allclose(cam.C_bc, C_BC_NADIR)
    np.testing.assert_allclose(cam.lever_arm_b_m, [0.1, 1.0, -0.5])
    tilted = PinholeCamera.from_config(CameraConfig(boresight_deg=[1.0, 0.0, 0.0]))
    axis = tilted.C_bc @ np.array([0.0, 0.0, 1.0])  # optical axis in body axes: down, tilted by 1 deg
    assert math.degrees(math.acos(-axis[2])) == pytest.approx(1.0)


def test_camera_pose_nadir_level_flight(demo_truth_coarse):
    tr = demo_truth_coarse
    cam = PinholeCamera(lever_arm_b_m=[0.0, 2.0, -1.0])
    i = 100  # straight and level on the first leg
    pos, C_ec = camera_pose(tr, i, cam)
    C_en = earth.C_en(tr.lat_rad[i], tr.lon_rad[i])
    C_nb = C_nb_from_euler(tr.roll_rad[i], tr.pitch_rad[i], tr.heading_rad[i])
    r = np.array(earth.geodetic_to_ecef(tr.lat_rad[i], tr.lon_rad[i], tr.h_m[i]))
    np.testing.assert_allclose(pos, r + C_en @ C_nb @ [0.0, 2.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(C_ec, C_en @ C_nb @ C_BC_NADIR, atol=1e-12)
    # the optical axis points down: the point below projects to the principal point
    below = np.array(earth.geodetic_to_ecef(tr.lat_rad[i], tr.lon_rad[i], 0.0))
    uv, z = world_to_pixel(below + C_en @ C_nb @ [0.0, 2.0, -1.0], pos, C_ec, cam)
    np.testing.assert_allclose(uv[0], cam.K[:2, 2], atol=0.05)
    assert z[0] == pytest.approx(tr.h_m[i], rel=1e-3)
    # interpolated time between samples lies between the neighbouring poses
    p0, _ = camera_pose(tr, i, cam)
    p1, _ = camera_pose(tr, i + 1, cam)
    pm, _ = camera_pose(tr, 0.5 * (tr.t_s[i] + tr.t_s[i + 1]), cam)
    np.testing.assert_allclose(pm, 0.5 * (p0 + p1), atol=1e-3)
