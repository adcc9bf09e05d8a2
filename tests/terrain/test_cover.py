"""Forced land cover ([[terrain.cover]], oins.terrain.cover): validation, geometry, heights and
classes, and that the rendered frames over it give the Harris detector (next to) no corners."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oins.errors import ScenarioError
from oins.scenarios.schema import load_scenario
from oins.terrain import landcover as lc
from oins.terrain.cover import CoverRegion, ForcedCover
from oins.terrain.tiles import TerrainModel

WATER = "{kind='water', lat_min_deg=45.005, lat_max_deg=45.025, lon_min_deg=45.005, lon_max_deg=45.030}"
FOREST = "{kind='forest', lat_min_deg=45.030, lat_max_deg=45.045, lon_min_deg=44.99, lon_max_deg=45.01}"


@pytest.mark.parametrize("cover, words", [
    ("[{kind='lava', lat_min_deg=45.0, lat_max_deg=45.1, lon_min_deg=45.0, lon_max_deg=45.1}]", "terrain.cover[0].kind"),
    ("[{kind='water', lat_min_deg=45.1, lat_max_deg=45.0, lon_min_deg=45.0, lon_max_deg=45.1}]", "lat_min_deg"),
    ("[{kind='water', lat_min_deg=45.0, lat_max_deg=45.1, lon_min_deg=45.0}]", "lon_max_deg"),
    ("[{kind='water', lat_min_deg=45.0, lat_max_deg=45.1, lon_min_deg=45.0, lon_max_deg='45.1'}]",
     "terrain.cover[0].lon_max_deg"),
    ("[{kind='water', lat_min_deg=45.0, lat_max_deg=45.1, lon_min_deg=45.0, lon_max_deg=45.1, depth_m=3}]",
     "depth_m"),
])
def test_bad_cover_is_refused_naming_the_key(cover, words):
    with pytest.raises(ScenarioError) as exc:
        load_scenario("demo", [f"terrain.cover={cover}"])
    assert words in str(exc.value)


def test_signed_distance_of_a_box_in_the_plane():
    t = TerrainModel.from_scenario(load_scenario("demo"))
    fc = ForcedCover([CoverRegion(kind="water", lat_min_deg=45.0, lat_max_deg=45.02, lon_min_deg=45.0,
                                  lon_max_deg=45.03)], t.geodetic_to_plane)
    lat = np.radians([45.01, 45.01, 45.025, 45.0199])
    lon = np.radians([45.015, 45.035, 45.015, 45.015])
    d = fc.inside_m(*t.geodetic_to_plane(lat, lon), "water")
    # centre: 1111 m from the north and south edges (the nearest), E-W half-width is 1180 m
    assert d[0] == pytest.approx(0.01 * 111132, rel=0.01)
    assert d[1] < 0 and d[2] == pytest.approx(-0.005 * 111132, rel=0.02)
    assert 0 < d[3] < 15.0
    assert np.all(fc.inside_m(*t.geodetic_to_plane(lat, lon), "forest") == -np.inf)


def test_forced_water_is_flat_and_water_and_forced_forest_is_forest():
    sc = load_scenario("demo", [f"terrain.cover=[{WATER}, {FOREST}]"])
    t = TerrainModel.from_scenario(sc)
    rng = np.random.default_rng(1)
    lat_w = np.radians(rng.uniform(45.008, 45.022, 200))
    lon_w = np.radians(rng.uniform(45.008, 45.027, 200))
    np.testing.assert_allclose(t.height_at(lat_w, lon_w), sc.terrain.base_height_m)
    assert np.all(t.land_cover_at(lat_w, lon_w) == lc.WATER)
    lat_f = np.radians(rng.uniform(45.032, 45.043, 200))
    lon_f = np.radians(rng.uniform(44.992, 45.008, 200))
    cls = t.land_cover_at(lat_f, lon_f)
    assert np.all((cls == lc.FOREST) | (cls == lc.WATER))  # natural rivers and lakes stay
    assert np.mean(cls == lc.FOREST) > 0.8
    # outside the boxes the terrain is the scenario's own
    plain = TerrainModel.from_scenario(load_scenario("demo"))
    lat_o, lon_o = np.radians([44.98, 45.06]), np.radians([44.97, 45.06])
    np.testing.assert_array_equal(t.height_at(lat_o, lon_o), plain.height_at(lat_o, lon_o))


def test_forced_cover_has_a_natural_outline():
    """The cover's ground is the box with a hash-seeded outline: along an edge the shore wanders in
    and out (within OUTLINE_M, by tens of metres, differently for another seed), and the corners
    are rounded (a box corner itself is outside)."""
    from oins.terrain.cover import CORNER_M, OUTLINE_M

    t = TerrainModel.from_scenario(load_scenario("demo"))
    region = CoverRegion(kind="water", lat_min_deg=45.0, lat_max_deg=45.02, lon_min_deg=45.0, lon_max_deg=45.03)

    def offsets(seed):
        fc = ForcedCover([region], t.geodetic_to_plane, seed)
        q = fc.quads[0]
        a, b = q[3], q[2]  # the north edge, west to east
        along = (b - a) / np.linalg.norm(b - a)
        out = np.array([-along[1], along[0]])  # outwards (north)
        u = np.linspace(400.0, np.linalg.norm(b - a) - 400.0, 60)  # clear of the rounded corners
        v = np.linspace(-1.5 * OUTLINE_M, 1.5 * OUTLINE_M, 301)
        P = a + u[:, None, None] * along + v[None, :, None] * out
        inside = fc.cover_m(P[..., 0], P[..., 1], "water") > 0
        return v[np.argmin(inside, axis=1)], fc, q  # the first point outside, from inside out

    off, fc, q = offsets(t.seed)
    assert np.all(np.abs(off) <= OUTLINE_M + 1.0)
    assert off.std() > 20.0 and off.max() - off.min() > 80.0
    other, _, _ = offsets(t.seed + 1)
    assert np.abs(other - off).mean() > 10.0
    np.testing.assert_array_equal(offsets(t.seed)[0], off)  # a function of the seed alone
    # the corners are rounded: the box's corner is outside, a point CORNER_M inside it along the diagonal in
    c = q[2]
    inward = (q[0] - q[2]) / np.linalg.norm(q[0] - q[2])
    assert fc.cover_m(np.array([c[0]]), np.array([c[1]]), "water")[0] < 0
    deep = c + inward * (2.0 * CORNER_M + 2.0 * OUTLINE_M)
    assert fc.cover_m(np.array([deep[0]]), np.array([deep[1]]), "water")[0] > 0


def test_dem_terrain_refuses_cover():
    with pytest.raises(ScenarioError, match="procedural"):
        load_scenario("demo", ["terrain.source=dem", "terrain.dem_path=x.tif", f"terrain.cover=[{WATER}]"])


def test_seed_male_water_frames_over_the_cover_have_too_few_tracks():
    """The rendered frames of seed-male-water, four frames at 2 Hz each: over the forced lake
    (990 s) and the forced forest (1200 s) the front end keeps fewer tracked points (seen at
    least twice) than the fade threshold, over the ordinary ground before it (600 s) hundreds.
    (Raw Harris corners are not the measure: the sensor's shot noise in the dark forest gives
    corners that no frame repeats.) Measured: 367 / 0 / 9 (run seeds 1-3 at 1200 s: 9, 8, 6; at
    1190 s: 10, 6, 11). Before the canopy's packed crowns (a smooth 7 m value-noise lattice of
    about the same contrast) 1200 s kept 27..30 (seeds 1, 2: 30, 29; 1190 s: 35, 27): the relief's
    shading and the lake's shore at Harris's absolute floor, which the crowns' texel-scale pattern
    breaks up. It holds only for a faint canopy: crowns of 2 % contrast keep 24, of 3 % 42, 5 % 127."""
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.trajectory import generate

    sc = load_scenario("seed-male-water")
    assert sc.route.duration_s == 2400.0 and len(sc.terrain.cover) == 2
    import dataclasses

    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.5), duration_s=1210.0)
    counts = {}
    r = ScenarioRenderer(sc)
    try:
        for t0 in (600.0, 990.0, 1200.0):
            tracker = sc.vision.tracker()
            for k in range(4):
                t_s = t0 + 0.5 * k
                ft = tracker.step(r.render_time(truth, t_s, depth=False).rgb, t_s)
            counts[t0] = int(np.sum(np.asarray(ft.n_obs) >= 2))
    finally:
        r.close()
    assert counts[990.0] < sc.filter.fade_min_tracks, counts
    assert counts[1200.0] < sc.filter.fade_min_tracks, counts
    assert counts[600.0] > 20 * sc.filter.fade_min_tracks, counts
    assert math.isclose(sc.filter.fade_min_tracks, 12)
