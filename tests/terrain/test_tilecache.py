"""Disk cache of tile textures: exact copies, keyed by the terrain's parameters, corrupt files rebuilt."""

import numpy as np

from oins.terrain.config import TerrainConfig
from oins.terrain.tiles import TerrainModel

CFG = dict(texel_m=32.0, mesh_spacing_m=256.0)


def test_cached_texture_is_the_built_one(tmp_path):
    a = TerrainModel(TerrainConfig(**CFG), 7, tile_cache=tmp_path)
    ta = a.tile(2, -1)
    assert a.tile_cache.misses == 1 and a.tile_cache.hits == 0
    b = TerrainModel(TerrainConfig(**CFG), 7, tile_cache=tmp_path)
    tb = b.tile(2, -1)
    assert b.tile_cache.hits == 1
    assert np.array_equal(ta.texture, tb.texture) and np.array_equal(ta.classes, tb.classes)
    fresh = TerrainModel(TerrainConfig(**CFG), 7, tile_cache=None).tile(2, -1)
    assert np.array_equal(fresh.texture, tb.texture)
    # another parameter, another key: built, not read
    c = TerrainModel(TerrainConfig(forest_fraction=0.5, **CFG), 7, tile_cache=tmp_path)
    c.tile(2, -1)
    assert c.tile_cache.hits == 0 and c.tile_cache.misses == 1
    d = TerrainModel(TerrainConfig(**CFG), 8, tile_cache=tmp_path)
    d.tile(2, -1)
    assert d.tile_cache.hits == 0


def test_corrupt_file_is_rebuilt(tmp_path):
    a = TerrainModel(TerrainConfig(**CFG), 7, tile_cache=tmp_path)
    ref = a.tile(0, 0).texture.copy()
    files = list(tmp_path.rglob("*.npz"))
    assert len(files) == 1
    files[0].write_bytes(b"not a zip")
    b = TerrainModel(TerrainConfig(**CFG), 7, tile_cache=tmp_path)
    assert np.array_equal(b.tile(0, 0).texture, ref)
    assert b.tile_cache.hits == 0 and b.tile_cache.misses == 1
