"""Rotations: the oins Euler convention, quaternions."""

import math

import numpy as np
import pytest

from oins import rotations as R


def test_euler_convention_axes():
    # heading 90 deg (east), level: the nose (body y) points east, right wing (x) south
    C = R.C_nb_from_euler(0.0, 0.0, math.pi / 2)
    assert C @ [0, 1, 0] == pytest.approx([1, 0, 0], abs=1e-15)
    assert C @ [1, 0, 0] == pytest.approx([0, -1, 0], abs=1e-15)
    # pitch up 10 deg, heading north: the nose rises
    C = R.C_nb_from_euler(0.0, math.radians(10), 0.0)
    assert (C @ [0, 1, 0])[2] == pytest.approx(math.sin(math.radians(10)))
    # roll +20 deg: right wing down
    C = R.C_nb_from_euler(math.radians(20), 0.0, 0.0)
    assert (C @ [1, 0, 0])[2] == pytest.approx(-math.sin(math.radians(20)))


def test_euler_round_trip():
    rng = np.random.default_rng(0)
    roll = rng.uniform(-1.5, 1.5, 100)
    pitch = rng.uniform(-1.4, 1.4, 100)
    heading = rng.uniform(0, 2 * math.pi, 100)
    r2, p2, h2 = R.euler_from_C_nb(R.C_nb_from_euler(roll, pitch, heading))
    assert np.allclose(r2, roll) and np.allclose(p2, pitch)
    assert np.allclose(np.angle(np.exp(1j * (h2 - heading))), 0, atol=1e-12)


def test_quaternions():
    rng = np.random.default_rng(1)
    rv = rng.normal(0, 1, (20, 3))
    rv *= np.minimum(1.0, 3.0 / np.linalg.norm(rv, axis=1))[:, None]  # angles below pi
    q = R.quat_from_rotvec(rv)
    C = R.dcm_from_quat(q)
    assert np.allclose(R.rotvec_from_dcm(C), rv, atol=1e-12)
    assert np.allclose(R.dcm_from_quat(R.quat_from_dcm(C)), C, atol=1e-12)
    # product composes like matrices
    q2 = R.quat_from_rotvec(rng.normal(0, 1, (20, 3)))
    assert np.allclose(R.dcm_from_quat(R.quat_multiply(q, q2)), C @ R.dcm_from_quat(q2), atol=1e-12)
    # tiny rotation vector: series branch
    assert R.quat_from_rotvec(np.array([1e-12, 0, 0])) == pytest.approx([1, 5e-13, 0, 0])


def test_skew():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-2.0, 0.5, 4.0])
    assert R.skew(a) @ b == pytest.approx(np.cross(a, b))


def test_nadir_camera_points_down():
    assert np.linalg.det(R.C_BC_NADIR) == pytest.approx(1.0)
    assert R.C_BC_NADIR @ [0, 0, 1] == pytest.approx([0, 0, -1])
