"""Tiles: geodetic anchoring, seamless edges, determinism from seed + index, land cover, cache."""

import math

import numpy as np
import pytest

from oins import earth
from oins.terrain import landcover as lc
from oins.terrain.config import TerrainConfig
from oins.terrain.tiles import TerrainModel

FAST = dict(texel_m=16.0, mesh_spacing_m=64.0)


@pytest.fixture(scope="module")
def model():
    return TerrainModel(TerrainConfig(**FAST), seed=7, ellipsoid=earth.PZ90,
                        origin_lat_rad=math.radians(45.0), origin_lon_rad=math.radians(45.0))


def test_vertices_are_exact_geodetic_points(model):
    t = model.tile(3, -2)
    xe = np.stack(earth.geodetic_to_ecef(t.lat_rad, t.lon_rad, t.h_m, earth.PZ90), axis=1)
    np.testing.assert_allclose(t.vertices_e_m(), xe, atol=1e-6)
    lat, lon, h = earth.ecef_to_geodetic(*t.vertices_e_m().T, ellipsoid=earth.PZ90)
    np.testing.assert_allclose(h, t.h_m, atol=1e-4)
    np.testing.assert_allclose(lat, t.lat_rad, atol=1e-11)
    # plane -> geodetic of the vertex grid and the model height
    g = slice(0, t.n_grid)
    x, y = model.geodetic_to_plane(t.lat_rad[g], t.lon_rad[g])
    assert np.abs(x - np.round(x / 64.0) * 64.0).max() < 1e-6
    np.testing.assert_allclose(model.height_m(x, y), t.h_m[g], atol=1e-6)
    # tile frame: float32 keeps sub-millimetre
    assert np.abs(t.vertices_t_m.astype(np.float32) - t.vertices_t_m).max() < 2e-4


def test_neighbour_edges_coincide(model):
    a, b, c = model.tile(0, 0), model.tile(1, 0), model.tile(0, 1)
    n = int(round(model.config.tile_size_m / model.config.mesh_spacing_m)) + 1
    assert a.n_grid == n * n
    va, vb, vc = (t.vertices_e_m()[:n * n].reshape(n, n, 3) for t in (a, b, c))
    np.testing.assert_allclose(va[:, -1], vb[:, 0], atol=1e-6)  # east edge of a = west edge of b
    np.testing.assert_allclose(va[-1, :], vc[0, :], atol=1e-6)  # north edge of a = south edge of c


def test_tile_depends_only_on_seed_and_index():
    cfg = TerrainConfig(**FAST)
    m1 = TerrainModel(cfg, 7)
    m2 = TerrainModel(cfg, 7)
    m2.tile(5, 5)  # a different history
    a, b = m1.tile(-4, 9), m2.tile(-4, 9)
    assert np.array_equal(a.vertices_t_m, b.vertices_t_m) and np.array_equal(a.texture, b.texture)
    c = TerrainModel(cfg, 8).tile(-4, 9)
    assert not np.array_equal(a.texture, c.texture)


def test_land_cover_has_every_class_and_water_is_flat():
    cfg = TerrainConfig(texel_m=32.0, mesh_spacing_m=128.0, snow_line_m=650.0)
    m = TerrainModel(cfg, 7)
    from oins.terrain.texture import build_texture

    rgb, cls = build_texture(m.heightfield, 7, cfg, -12288.0, -12288.0, 24576.0, 48.0)
    share = np.bincount(cls.ravel(), minlength=6) / cls.size
    assert share[lc.FIELD] > 0.3 and 0.1 < share[lc.FOREST] < 0.5
    assert 0.01 < share[lc.WATER] < 0.2 and share[lc.VILLAGE] > 0.01 and share[lc.ROAD] > 0.001
    assert share[lc.SNOW] > 0.0
    # water is feature-poor: tiny colour spread; fields vary
    assert rgb[cls == lc.WATER].std(axis=0).max() < 3.0
    assert rgb[cls == lc.FIELD].std(axis=0).max() > 15.0
    # lakes are flat at the base height
    lake = m.heightfield.evaluate(np.linspace(-2e4, 2e4, 400)[:, None], np.linspace(-2e4, 2e4, 400)[None, :])
    assert np.allclose(lake["h_m"][lake["lake"]], cfg.base_height_m)


def test_cache_evicts_least_recently_used():
    m = TerrainModel(TerrainConfig(texel_m=64.0, mesh_spacing_m=256.0, max_tiles=4), 1)
    for i in range(6):
        m.tile(i, 0)
    assert m.cached_indices() == [(2, 0), (3, 0), (4, 0), (5, 0)]
    m.tile(2, 0)
    m.tile(9, 0)
    assert m.cached_indices() == [(4, 0), (5, 0), (2, 0), (9, 0)]
    assert m.tiles_built == 7 and m.tiles_evicted == 3
    t = m.tile(9, 1, texture=False)
    assert t.texture is None and m.tile(9, 1).texture is not None


def test_mesh_height_by_vertical_ray_cast(model):
    from oins.terrain.raycast import TerrainRaycaster

    t = model.tile(2, 2)
    rc = TerrainRaycaster(model)
    idx = np.array([0, 17, 100, t.n_grid - 40])  # grid vertices (the skirt lies under the neighbours)
    h = rc.mesh_height_m(t.lat_rad[idx], t.lon_rad[idx])
    np.testing.assert_allclose(h, t.h_m[idx], atol=0.02)  # at the vertices the mesh is the model
    # between vertices: close to the analytic model (32..64 m linear interpolation of smooth relief)
    rng = np.random.default_rng(3)
    x = t.x0_m + rng.uniform(0, t.size_m, 50)
    y = t.y0_m + rng.uniform(0, t.size_m, 50)
    lat, lon = model.plane_to_geodetic(x, y)
    assert np.abs(rc.mesh_height_m(lat, lon) - model.height_m(x, y)).max() < 5.0


def test_land_cover_at_points(model):
    t = model.tile(1, 1)
    n = t.classes.shape[0]
    rng = np.random.default_rng(4)
    r, c = rng.integers(0, n, 200), rng.integers(0, n, 200)
    x = t.x0_m + (c + 0.5) * model.texel_m
    y = t.y0_m + t.size_m - (r + 0.5) * model.texel_m
    lat, lon = model.plane_to_geodetic(x, y)
    np.testing.assert_array_equal(model.land_cover_at(lat, lon), t.classes[r, c])
