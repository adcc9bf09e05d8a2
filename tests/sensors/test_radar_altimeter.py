"""Radar altimeter: leading-edge range over flat ground in closed form, noise, range limit, stage."""

import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from oins import earth
from oins.rotations import C_nb_from_euler
from oins.scenarios.runner import fly
from oins.scenarios.schema import parse_scenario
from oins.scenarios.trajectory import generate
from oins.sensors.radar_altimeter import RadarAltimeter, RadarAltimeterConfig
from oins.terrain.config import TerrainConfig
from oins.terrain.tiles import TerrainModel

LAT, LON = math.radians(45.0), math.radians(45.0)


@pytest.fixture(scope="module")
def flat():
    """Flat terrain at 200 m (no relief)."""
    return TerrainModel(TerrainConfig(relief_m=0.0, base_height_m=200.0), seed=3, origin_lat_rad=LAT, origin_lon_rad=LON)


def _pose(h_m, roll_deg=0.0, pitch_deg=0.0, heading_deg=30.0):
    pos = np.array(earth.geodetic_to_ecef(LAT + 1e-4, LON - 2e-4, h_m))
    C_eb = earth.C_en(LAT + 1e-4, LON - 2e-4) @ C_nb_from_euler(math.radians(roll_deg), math.radians(pitch_deg),
                                                               math.radians(heading_deg))
    return pos, C_eb


def test_flat_ground_level_and_banked(flat):
    ra = RadarAltimeter(flat, RadarAltimeterConfig(beam_half_angle_deg=20.0))
    # the terrain mesh really is flat here
    assert ra.caster.mesh_height_m(LAT + 1e-4, LON - 2e-4)[0] == pytest.approx(200.0, abs=0.01)
    assert ra.true_range_m(*_pose(4000.0)) == pytest.approx(3800.0, abs=0.05)
    # tilted less than the half-angle: the leading edge is still the vertical
    assert ra.true_range_m(*_pose(4000.0, roll_deg=15.0)) == pytest.approx(3800.0, abs=0.1)
    assert ra.true_range_m(*_pose(4000.0, pitch_deg=-12.0, roll_deg=8.0)) == pytest.approx(3800.0, abs=0.1)
    # tilted beyond it: the beam edge, 3800 / cos(30 - 20 deg)
    assert ra.true_range_m(*_pose(4000.0, roll_deg=30.0)) == pytest.approx(3800.0 / math.cos(math.radians(10.0)), abs=0.1)


def test_range_limit(flat):
    ra = RadarAltimeter(flat, RadarAltimeterConfig(max_range_m=3000.0))
    assert math.isnan(ra.true_range_m(*_pose(4000.0)))
    assert ra.true_range_m(*_pose(3000.0)) == pytest.approx(2800.0, abs=0.05)


def _scenario(**sections):
    data = tomllib.loads(resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text())
    for k in ("imu", "gnss", "faults", "camera", "terrain", "vision"):
        data.pop(k, None)
    data.update(sections)
    return parse_scenario(data)


def test_noise_statistics_over_flat_ground(flat):
    cfg = RadarAltimeterConfig(noise_floor_m=0.5, noise_fraction=0.002, bias_m=1.0, rate_hz=20.0)
    sc = _scenario()
    truth = generate(sc.route.spec(), duration_s=60.0)
    d = RadarAltimeter(flat, cfg).simulate(truth, np.random.default_rng(4))
    assert len(d.t_s) == 1201 and d.valid.all()
    assert np.allclose(d.true_range_m, 3800.0, atol=0.1)
    err = d.range_m - d.true_range_m
    sigma = 0.5 + 0.002 * 3800.0
    assert np.std(err) == pytest.approx(sigma, rel=0.08)
    assert np.mean(err) == pytest.approx(1.0, abs=4 * sigma / math.sqrt(len(err)))


def test_stage_writes_radalt(tmp_path):
    sc = _scenario(terrain={"relief_m": 0.0}, radar_altimeter={"rate_hz": 2.0})
    m = fly(sc, tmp_path / "a", duration_s=10.0)
    r = m["radar_altimeter"]
    assert r["samples"] == 21 and r["valid_fraction"] == 1.0
    assert r["true_range_min_m"] == pytest.approx(4000.0 - 200.0, abs=0.1)
    fly(sc, tmp_path / "b", duration_s=10.0)
    assert (tmp_path / "a" / "radalt.parquet").read_bytes() == (tmp_path / "b" / "radalt.parquet").read_bytes()


def test_frame_about_equals_the_numpy_cross_construction():
    # the beam frame from Python-float cross products: the bits of np.cross / np.column_stack
    from oins.sensors.radar_altimeter import _frame_about

    rng = np.random.default_rng(7)
    axes = rng.standard_normal((500, 3))
    axes[:100, 0] += 4.0  # |x| > 0.9 once normalised: the other helper axis
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    for a in axes:
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, a)
        x /= np.linalg.norm(x)
        want = np.column_stack([x, np.cross(a, x), a])
        got = _frame_about(a)
        np.testing.assert_array_equal(got, want)
        assert got.flags["C_CONTIGUOUS"]
