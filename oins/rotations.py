"""Rotations: direction cosine matrices, Euler angles of the oins convention, quaternions.

Convention (see the ``oins`` package docstring): n = ENU, b = (x right wing, y nose,
z up). ``C_nb`` maps body vectors to ENU. Heading ``psi`` is the true heading, from north
towards east (clockwise seen from above); pitch ``theta`` is positive nose up; roll
``gamma`` is positive right wing down. ``C_nb = Rz(-psi) @ Rx(theta) @ Ry(gamma)``
with active elementary rotations. Quaternions are Hamilton, scalar first (``q_wxyz``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def skew(v) -> np.ndarray:
    """Cross-product matrix of (..., 3) vectors: ``skew(a) @ b == cross(a, b)``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def C_nb_from_euler(roll_rad, pitch_rad, heading_rad) -> np.ndarray:
    """Body-to-ENU DCM from roll, pitch, heading (rad); shape (..., 3, 3)."""
    angles = np.stack(np.broadcast_arrays(-np.asarray(heading_rad, float), pitch_rad, roll_rad), axis=-1)
    return Rotation.from_euler("ZXY", angles.reshape(-1, 3)).as_matrix().reshape(angles.shape[:-1] + (3, 3))


def euler_from_C_nb(C_nb):
    """Roll, pitch, heading (rad) from a body-to-ENU DCM (..., 3, 3). Heading in [0, 2 pi)."""
    C = np.asarray(C_nb, dtype=float)
    # Third row of C_nb = Rz(-psi) Rx(theta) Ry(gamma): [-cos(theta) sin(gamma), sin(theta), cos(theta) cos(gamma)]
    pitch = np.arcsin(np.clip(C[..., 2, 1], -1.0, 1.0))
    roll = np.arctan2(-C[..., 2, 0], C[..., 2, 2])
    # Second column (nose in ENU): [sin(psi) cos(theta), cos(psi) cos(theta), sin(theta)]
    heading = np.mod(np.arctan2(C[..., 0, 1], C[..., 1, 1]), 2.0 * np.pi)
    return roll, pitch, heading


def quat_from_dcm(C) -> np.ndarray:
    """Hamilton quaternion (w, x, y, z) of a DCM (..., 3, 3), with w >= 0."""
    C = np.asarray(C, dtype=float)
    q_xyzw = Rotation.from_matrix(C.reshape(-1, 3, 3)).as_quat()
    q = np.concatenate([q_xyzw[:, 3:], q_xyzw[:, :3]], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(C.shape[:-2] + (4,))


def dcm_from_quat(q_wxyz) -> np.ndarray:
    """DCM of Hamilton quaternions (..., 4) scalar first."""
    q = np.asarray(q_wxyz, dtype=float)
    flat = q.reshape(-1, 4)
    m = Rotation.from_quat(np.concatenate([flat[:, 1:], flat[:, :1]], axis=1)).as_matrix()
    return m.reshape(q.shape[:-1] + (3, 3))


def quat_multiply(p_wxyz, q_wxyz) -> np.ndarray:
    """Hamilton product p * q of (..., 4) quaternions, scalar first."""
    p = np.asarray(p_wxyz, dtype=float)
    q = np.asarray(q_wxyz, dtype=float)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_from_rotvec(rotvec_rad) -> np.ndarray:
    """Quaternion (..., 4) of rotation vectors (..., 3), rad; exact for any angle."""
    r = np.asarray(rotvec_rad, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x with its series near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), k * r], axis=-1)


def rotvec_from_dcm(C) -> np.ndarray:
    """Rotation vector (..., 3), rad, of DCMs (..., 3, 3)."""
    C = np.asarray(C, dtype=float)
    return Rotation.from_matrix(C.reshape(-1, 3, 3)).as_rotvec().reshape(C.shape[:-2] + (3,))


#: Camera axes (OpenCV: x right, y down, z along the optical axis) of a nadir camera in
#: the body frame: image x = right wing, image y = towards the tail, optical axis = down.
C_BC_NADIR = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
