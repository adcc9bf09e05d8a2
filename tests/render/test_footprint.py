"""Swath of the nadir camera at 4000 m (the seed's figures): 5000 m level, about 5500 m at 15 deg bank."""

import math

import numpy as np
import pytest

from oins import earth
from oins.render.renderer import ScenarioRenderer
from oins.rotations import C_nb_from_euler
from oins.scenarios.schema import parse_scenario
from oins.terrain.raycast import TerrainRaycaster

LAT, LON, H = 45.2, 45.3, 4000.0


@pytest.fixture(scope="module")
def flat_renderer():
    sc = parse_scenario({
        "name": "flat", "seed": 3,
        "route": {"ground_speed_kmh": 110.0, "waypoints": [
            {"lat_deg": LAT, "lon_deg": LON, "h_m": H}, {"lat_deg": LAT + 0.1, "lon_deg": LON, "h_m": H}]},
        "terrain": {"relief_m": 0.0, "base_height_m": 0.0, "lake_fraction": 0.0, "river_width_m": 0.0,
                    "texel_m": 32.0, "mesh_spacing_m": 128.0},
        "camera": {"width_px": 640, "height_px": 480, "hfov_deg": 64.0},
    })
    r = ScenarioRenderer(sc)
    yield r
    r.close()


def _pose(roll_deg, cam):
    lat, lon = math.radians(LAT), math.radians(LON)
    C_eb = earth.C_en(lat, lon) @ C_nb_from_euler(math.radians(roll_deg), 0.0, 0.0)
    return np.array(earth.geodetic_to_ecef(lat, lon, H)), C_eb @ cam.C_bc


def _swath(renderer, roll_deg):
    cam = renderer.camera
    pos, C_ec = _pose(roll_deg, cam)
    rc = TerrainRaycaster(renderer.terrain)
    mid = 0.5 * (cam.height_px - 1)
    pts, hit = rc.cast(pos, C_ec, np.array([[-0.5, mid], [cam.width_px - 0.5, mid]]), cam)
    assert hit.all()
    swath_rc = float(np.linalg.norm(pts[1] - pts[0]))
    # the same from the rendered depth buffer: outermost pixel centres, plus half a pixel each side
    frame = renderer.render(pos, C_ec)
    row = int(round(mid))
    ends = []
    for u in (0, cam.width_px - 1):
        ray = cam.pixel_rays(np.array([[u, row]]))[0]
        ends.append(pos + C_ec @ (ray * frame.depth_m[row, u]))
    swath_px = float(np.linalg.norm(ends[1] - ends[0])) * cam.width_px / (cam.width_px - 1)
    return swath_rc, swath_px


def test_nadir_swath_5000m(flat_renderer):
    swath_rc, swath_px = _swath(flat_renderer, 0.0)
    assert swath_rc == pytest.approx(5000.0, rel=0.01)
    assert swath_rc == pytest.approx(2 * H * math.tan(math.radians(32.0)), rel=1e-3)  # flat-Earth closed form
    assert swath_px == pytest.approx(swath_rc, rel=2e-3)


def test_banked_swath_about_5500m(flat_renderer):
    swath_rc, swath_px = _swath(flat_renderer, 15.0)
    closed = H * (math.tan(math.radians(47.0)) + math.tan(math.radians(17.0)))  # 5512 m on a plane
    assert swath_rc == pytest.approx(5500.0, rel=0.02)
    assert swath_rc == pytest.approx(closed, rel=3e-3)  # Earth curvature lengthens the far side slightly
    assert swath_px == pytest.approx(swath_rc, rel=3e-3)


def test_curvature_drop_in_flat_terrain(flat_renderer):
    """A zero-relief terrain is the ellipsoid, not a plane: 2.5 km off nadir it lies d^2 / 2R below the tangent."""
    cam = flat_renderer.camera
    pos, C_ec = _pose(0.0, cam)
    rc = TerrainRaycaster(flat_renderer.terrain)
    pts, hit = rc.cast(pos, C_ec, np.array([[-0.5, 239.5], [319.5, 239.5]]), cam)
    lat, lon, h = earth.ecef_to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2])
    np.testing.assert_allclose(h, 0.0, atol=0.02)  # on the mesh: chords of 128 m sag < 1 mm
    d = np.linalg.norm(pts[0] - pts[1])
    up = earth.C_en(math.radians(LAT), math.radians(LON))[:, 2]
    drop = float((pts[1] - pts[0]) @ up)
    assert drop == pytest.approx(d**2 / (2 * 6.37e6), rel=0.02)
