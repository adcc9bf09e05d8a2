"""Camera calibration errors (seed 2.3, eq 24-32): the renderer draws with the TRUE camera
(nominal + the [camera] error keys), the estimator's camera is the NOMINAL one."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from oins.render.camera import PinholeCamera
from oins.render.config import CameraConfig
from oins.rotations import C_BC_NADIR

ERRORS = dict(focal_error_ppm=20000.0, principal_point_error_px=[2.5, -1.5], boresight_error_deg=[0.6, -0.4, 0.6],
              dist_coeffs_error=[-0.03, 0.0, 0.0, 0.0, 0.0])


def test_true_camera_is_nominal_plus_errors():
    nominal_cfg = CameraConfig(width_px=640, height_px=480, boresight_deg=[0.2, 0.0, -0.1])
    cfg = nominal_cfg.model_copy(update=ERRORS)
    nom, true = PinholeCamera.from_config(cfg), PinholeCamera.true_from_config(cfg)
    ref = PinholeCamera.from_config(nominal_cfg)
    # the nominal camera ignores the error keys
    assert np.array_equal(nom.K, ref.K) and np.array_equal(nom.C_bc, ref.C_bc)
    assert np.array_equal(nom.dist_coeffs, ref.dist_coeffs)
    assert not nominal_cfg.has_calibration_error and cfg.has_calibration_error
    fx = 320.0 / math.tan(math.radians(32.0))
    assert nom.K[0, 0] == pytest.approx(fx, rel=1e-15)
    assert true.K[0, 0] == pytest.approx(fx * 1.02, rel=1e-15) and true.K[1, 1] == true.K[0, 0]
    assert (true.K[0, 2], true.K[1, 2]) == (319.5 + 2.5, 239.5 - 1.5)
    np.testing.assert_allclose(true.dist_coeffs, [-0.03, 0, 0, 0, 0])
    # boresight error about the nominal camera axes: C_bc_true = C_bc_nominal R(error)
    R_err = Rotation.from_rotvec(np.radians(ERRORS["boresight_error_deg"])).as_matrix()
    np.testing.assert_allclose(true.C_bc, nom.C_bc @ R_err, atol=1e-15)
    np.testing.assert_allclose(nom.C_bc.T @ true.C_bc, R_err, atol=1e-15)
    # summary (metrics.json): the total boresight about the nadir camera axes
    s = PinholeCamera.true_from_config(CameraConfig(boresight_error_deg=[0.1, -0.2, 0.3])).summary()
    np.testing.assert_allclose(s["boresight_deg"], [0.1, -0.2, 0.3], atol=1e-12)
    assert s["fx_px"] == s["fy_px"] and s["cx_px"] == 319.5


@pytest.mark.parametrize("key, value", [
    ("principal_point_error_px", [1.0]), ("boresight_error_deg", [0.0, 0.0, 20.0]),
    ("focal_error_ppm", 2e5), ("dist_coeffs_error", [0.0] * 6)])
def test_bad_error_keys_refused(key, value):
    import pydantic

    with pytest.raises(pydantic.ValidationError):
        CameraConfig(**{key: value})


def _subpixel_peak(score):
    """Peak (x, y) of a 2-D score with a parabola through the neighbours on each axis."""
    y, x = np.unravel_index(np.argmax(score), score.shape)
    if not (0 < x < score.shape[1] - 1 and 0 < y < score.shape[0] - 1):
        return np.array([np.nan, np.nan])

    def off(a, b, c):
        d = a - 2 * b + c
        return 0.0 if d == 0 else 0.5 * (a - c) / d

    return np.array([x + off(*score[y, x - 1:x + 2]), y + off(*score[y - 1:y + 2, x])])


def test_rendered_point_lands_at_the_true_projection(demo_scenario):
    """A ground point (ray cast from the nominal camera) is found in the frame rendered with the
    errors at its projection through the TRUE camera, several pixels from the nominal one's."""
    import cv2

    from oins.render.pose import world_to_pixel
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.trajectory import generate
    from oins.terrain.config import TerrainConfig
    from oins.terrain.raycast import TerrainRaycaster

    cam = CameraConfig(width_px=160, height_px=120)
    terrain = TerrainConfig(texel_m=32.0, mesh_spacing_m=128.0, lake_fraction=0.0, forest_fraction=0.1)
    sc = demo_scenario.model_copy(update={"camera": cam, "terrain": terrain})
    sc_err = sc.model_copy(update={"camera": cam.model_copy(update=ERRORS)})
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=6.0)
    t = 5.0
    r_nom = ScenarioRenderer(sc)
    r_err = ScenarioRenderer(sc_err, terrain=r_nom.terrain)  # the same ground
    try:
        assert np.array_equal(r_err.nominal_camera.K, r_nom.camera.K)  # what the estimator is told
        f_nom, f_err = r_nom.render_time(truth, t), r_err.render_time(truth, t)
        np.testing.assert_array_equal(f_err.K, r_err.camera.K)  # a frame carries its true camera
        uu, vv = np.meshgrid(np.arange(24, 137, 16), np.arange(24, 97, 18))
        uv_nom = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
        pts, hit = TerrainRaycaster(r_nom.terrain).cast(f_nom.cam_pos_e_m, f_nom.C_ec, uv_nom, r_nom.camera)
        assert hit.all()
        uv_true, _ = world_to_pixel(pts, f_err.cam_pos_e_m, f_err.C_ec, r_err.camera)
        uv_wrong, _ = world_to_pixel(pts, f_err.cam_pos_e_m, f_err.C_ec, r_err.nominal_camera)
    finally:
        r_nom.close()
        r_err.close()
    shift = np.linalg.norm(uv_true - uv_nom, axis=1)
    assert np.median(shift) > 2.5  # the errors move the points by pixels
    g_nom = cv2.cvtColor(f_nom.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    g_err = cv2.cvtColor(f_err.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    half, search = 7, 8
    found = []
    for (u0, v0) in np.rint(uv_nom).astype(int):
        tpl = g_nom[v0 - half:v0 + half + 1, u0 - half:u0 + half + 1]
        win = g_err[v0 - half - search:v0 + half + search + 1, u0 - half - search:u0 + half + search + 1]
        score = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
        found.append(_subpixel_peak(score) + [u0 - search, v0 - search])  # where pixel (u0, v0) went
    found = np.array(found)
    ok = np.isfinite(found).all(axis=1)
    assert ok.mean() > 0.9
    err_true = np.linalg.norm(found[ok] - uv_true[ok], axis=1)
    err_nom = np.linalg.norm(found[ok] - uv_nom[ok], axis=1)
    err_wrong = np.linalg.norm(found[ok] - uv_wrong[ok], axis=1)
    assert np.median(err_true) < 0.3, np.median(err_true)
    assert np.median(err_nom) > 2.0 and np.median(err_wrong) > 2.0
