"""The onboard height map's bilinear lookup (one pass per block of cells)."""

import numpy as np


def test_bilinear_lookup_matches_the_nodes_across_blocks(demo_scenario):
    """height_plane_m equals the bilinear blend of node_heights at the cell's four nodes, for
    points spread over several 64-node blocks (negative indices included), for one point and
    for a 2-D array of points; and it is exact at the nodes."""
    from oins.terrain.onboard_map import BLOCK, OnboardHeightMap
    from oins.terrain.tiles import TerrainModel

    hm = OnboardHeightMap.for_terrain(TerrainModel.from_scenario(demo_scenario), demo_scenario.height_map)
    s = hm.spacing_m
    rng = np.random.default_rng(3)
    x = rng.uniform(-3 * BLOCK * s, 3 * BLOCK * s, 400)
    y = rng.uniform(-2 * BLOCK * s, 4 * BLOCK * s, 400)
    gx, gy = x / s, y / s
    i, j = np.floor(gx).astype(int), np.floor(gy).astype(int)
    a, b = gx - i, gy - j
    n = hm.node_heights
    want = ((1 - a) * (1 - b) * n(i, j) + a * (1 - b) * n(i + 1, j) + (1 - a) * b * n(i, j + 1) + a * b * n(i + 1, j + 1))
    assert len(set(zip(np.floor_divide(i, BLOCK).tolist(), np.floor_divide(j, BLOCK).tolist()))) > 10
    np.testing.assert_allclose(hm.height_plane_m(x, y), want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(hm.height_plane_m(x.reshape(20, 20), y.reshape(20, 20)), want.reshape(20, 20), atol=1e-9)
    np.testing.assert_allclose(hm.height_plane_m(x[:1], y[:1]), want[:1], atol=1e-9)
    # at the nodes, block edges included
    k = np.array([-BLOCK, -1, 0, BLOCK - 1, BLOCK, 2 * BLOCK + 5])
    np.testing.assert_allclose(hm.height_plane_m(k * s, k[::-1] * s), n(k, k[::-1]), atol=1e-9)
