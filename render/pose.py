"""Camera pose from the truth trajectory, and the world -> pixel projection used by the renderer.

``C_ec = C_en(lat, lon) @ C_nb @ C_bc`` (camera -> ECEF) and
``cam_pos_e = r_e(lat, lon, h) + C_en @ C_nb @ lever_arm_b`` (ECEF, m, float64).
:func:`world_to_pixel` is the exact projection that the renderer implements in OpenGL
(tests check the two agree to a small fraction of a pixel).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from oins import earth
from oins.errors import ValidationError


def body_pose(truth, index_or_time) -> tuple[np.ndarray, np.ndarray]:
    """Body position (3,) ECEF m and ``C_eb`` (3, 3) at a sample index (int) or a time (float, s).

    A float time between samples is interpolated: latitude, longitude and height
    linearly, attitude ``C_eb`` by spherical linear interpolation.
    """
    ell = truth.ellipsoid
    if isinstance(index_or_time, (int, np.integer)):
        i = int(index_or_time)
        if not -len(truth.t_s) <= i < len(truth.t_s):
            raise ValidationError("index", f"0..{len(truth.t_s) - 1}", i)
        lat, lon, h = truth.lat_rad[i], truth.lon_rad[i], truth.h_m[i]
        C_nb = _c_nb(truth, i)
        r = np.array(earth.geodetic_to_ecef(lat, lon, h, ell))
        return r, earth.C_en(lat, lon) @ C_nb
    t = float(index_or_time)
    ts = truth.t_s
    if not ts[0] - 1e-9 <= t <= ts[-1] + 1e-9:
        raise ValidationError("time", f"{ts[0]:.3f}..{ts[-1]:.3f} s", t)
    j = int(np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)) if len(ts) > 1 else 0
    if len(ts) == 1 or abs(t - ts[j]) < 1e-12:
        return body_pose(truth, j)
    if abs(t - ts[j + 1]) < 1e-12:
        return body_pose(truth, j + 1)
    a = (t - ts[j]) / (ts[j + 1] - ts[j])
    lat = (1 - a) * truth.lat_rad[j] + a * truth.lat_rad[j + 1]
    lon = (1 - a) * truth.lon_rad[j] + a * truth.lon_rad[j + 1]
    h = (1 - a) * truth.h_m[j] + a * truth.h_m[j + 1]
    C0 = earth.C_en(truth.lat_rad[j], truth.lon_rad[j]) @ _c_nb(truth, j)
    C1 = earth.C_en(truth.lat_rad[j + 1], truth.lon_rad[j + 1]) @ _c_nb(truth, j + 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([C0, C1])))
    C_eb = slerp([a]).as_matrix()[0]
    return np.array(earth.geodetic_to_ecef(lat, lon, h, ell)), C_eb


def _c_nb(truth, i: int) -> np.ndarray:
    from oins.rotations import C_nb_from_euler

    return C_nb_from_euler(truth.roll_rad[i], truth.pitch_rad[i], truth.heading_rad[i])


def camera_pose_from_body(r_b_e_m, C_eb, camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera centre (3,) ECEF m and ``C_ec`` (3, 3) from the body pose and the camera mount."""
    C_eb = np.asarray(C_eb, dtype=np.float64)
    pos = np.asarray(r_b_e_m, dtype=np.float64) + C_eb @ camera.lever_arm_b_m
    return pos, C_eb @ camera.C_bc


def camera_pose(truth, index_or_time, camera) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose from the truth trajectory.

    Parameters
    ----------
    truth : oins.scenarios.trajectory.Trajectory
    index_or_time : int sample index, or float time in s (interpolated)
    camera : PinholeCamera (its ``C_bc`` and ``lever_arm_b_m`` are used)

    Returns
    -------
    cam_pos_e_m : (3,) float64 ECEF camera centre, m
    C_ec : (3, 3) float64 camera -> ECEF
    """
    r, C_eb = body_pose(truth, index_or_time)
    return camera_pose_from_body(r, C_eb, camera)


def world_to_camera(points_e_m, cam_pos_e_m, C_ec) -> np.ndarray:
    """ECEF points (N, 3) m to the camera frame (N, 3) m: ``C_ec^T (p - cam)`` (float64)."""
    p = np.atleast_2d(np.asarray(points_e_m, dtype=np.float64))
    return (p - np.asarray(cam_pos_e_m, dtype=np.float64)) @ np.asarray(C_ec, dtype=np.float64)


def world_to_pixel(points_e_m, cam_pos_e_m, C_ec, camera) -> tuple[np.ndarray, np.ndarray]:
    """Project ECEF points (N, 3), m, to pixels: ``uv`` (N, 2) and depth z_c (N,), m.

    Identical to the renderer's projection (pixel centres at integer coordinates, see
    :mod:`oins.render.camera`). Points behind the camera get NaN pixels and depth <= 0.
    """
    return camera.project(world_to_camera(points_e_m, cam_pos_e_m, C_ec))
