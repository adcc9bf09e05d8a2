"""The onboard map's error field (oins.fusion.map_field): lattice weights, node bookkeeping in the filter."""

import math

import numpy as np

from oins import earth
from oins.fusion.filter import ErrorStateFilter
from oins.fusion.map_field import FREE, CorrectedMap, MapErrorGrid, ensure_nodes, field_m, node_slots
from oins.fusion.measurements import N_X, Nominal
from oins.fusion.strapdown import NavState

LAT0, LON0 = math.radians(45.0), math.radians(45.0)


def _grid(spacing=2000.0):
    return MapErrorGrid(LAT0, LON0, spacing, earth.WGS84)


def _geodetic(grid, e_m, n_m):
    m_m, n_r = earth.radii_of_curvature(LAT0, earth.WGS84)
    return LAT0 + np.asarray(n_m) / m_m, LON0 + np.asarray(e_m) / (n_r * math.cos(LAT0))


def test_weights_have_unit_norm_and_the_field_is_continuous():
    """sum w^2 = 1 everywhere (the field's variance is sigma^2 at every point); the field of
    random node values is continuous across cell borders and equals the node value at a node."""
    grid = _grid()
    rng = np.random.default_rng(0)
    e, n = rng.uniform(-9000, 9000, 500), rng.uniform(-9000, 9000, 500)
    ij, w = grid.corners(*_geodetic(grid, e, n))
    np.testing.assert_allclose(np.sum(w**2, axis=1), 1.0, atol=1e-12)
    assert np.all(w >= 0)
    # a nominal holding every node of a 12 x 12 patch with random values
    ii, jj = np.meshgrid(np.arange(-6, 6), np.arange(-6, 6), indexing="ij")
    nodes = np.column_stack([ii.ravel(), jj.ravel()])
    nom = Nominal(NavState(LAT0, LON0, 4000.0, np.zeros(3), np.array([1.0, 0, 0, 0])), earth.WGS84,
                  map_bias_m=rng.normal(0, 5, len(nodes)), map_node=nodes.copy())
    f = lambda e_m, n_m: field_m(nom, grid, *_geodetic(grid, np.atleast_1d(e_m), np.atleast_1d(n_m)))  # noqa: E731
    for border in (2000.0, -4000.0):  # east-west and north-south cell borders
        np.testing.assert_allclose(f(border - 1e-6, 1234.0), f(border + 1e-6, 1234.0), atol=1e-6)
        np.testing.assert_allclose(f(-777.0, border - 1e-6), f(-777.0, border + 1e-6), atol=1e-6)
    k = int(np.flatnonzero((nodes[:, 0] == 2) & (nodes[:, 1] == -3))[0])
    np.testing.assert_allclose(f(4000.0, -6000.0), nom.map_bias_m[k], atol=1e-6)
    # a node not started counts as 0
    nom.map_node[k] = FREE
    assert abs(f(4000.0, -6000.0)[0]) < 1e-6


def test_field_covariance_is_stationary_and_short_range():
    """Over independent node draws, the field's variance is sigma^2 at nodes and at cell centres,
    points in one cell are strongly correlated, points two cells apart not at all."""
    grid = _grid()
    rng = np.random.default_rng(1)
    ii, jj = np.meshgrid(np.arange(-3, 4), np.arange(-3, 4), indexing="ij")
    nodes = np.column_stack([ii.ravel(), jj.ravel()])
    pts_e = np.array([0.0, 1000.0, 1500.0, 4500.0])
    pts_n = np.array([0.0, 1000.0, 800.0, 4500.0])
    lat, lon = _geodetic(grid, pts_e, pts_n)
    draws = []
    for _ in range(4000):
        nom = Nominal(NavState(LAT0, LON0, 4000.0, np.zeros(3), np.array([1.0, 0, 0, 0])), earth.WGS84,
                      map_bias_m=rng.normal(0, 5, len(nodes)), map_node=nodes)
        draws.append(field_m(nom, grid, lat, lon))
    C = np.cov(np.array(draws).T)
    # variance 25 within 4 standard errors of a 4000-draw sample variance (25 * sqrt(2 / 4000) = 0.56)
    np.testing.assert_allclose(np.diag(C), 25.0, atol=4 * 0.56)
    assert C[1, 2] / 25.0 > 0.8  # one cell
    assert abs(C[0, 3]) / 25.0 < 4 * math.sqrt(1 / 4000)  # two cells apart: no common node


def _filter(n_nodes):
    nom = Nominal(NavState(LAT0, LON0, 4000.0, np.zeros(3), np.array([1.0, 0, 0, 0])), earth.WGS84,
                  map_bias_m=np.zeros(n_nodes), map_node=np.full((n_nodes, 2), FREE))
    return ErrorStateFilter(nom, np.eye(nom.n_states), np.zeros((12, 12)), (0.0, 0.0), 0.0, 0.0)


def test_nodes_start_once_and_the_farthest_gives_way():
    """A cell's four nodes start with prior sigma^2 and no cross-covariance; a second landmark in
    the same cell reuses them; when the slots are full the node farthest from the new cell is
    marginalized, never one of the cell's own."""
    grid = _grid()
    filt = _filter(6)
    i0 = N_X
    assert not filt.active[i0:i0 + 6].any()  # nothing in use before a landmark needs it
    filt.P[i0:i0 + 6, :] = 0.0
    filt.P[:, i0:i0 + 6] = 0.0
    ij, _ = grid.corners(*_geodetic(grid, np.array([500.0]), np.array([500.0])))
    counts = {}
    s1 = ensure_nodes(filt, grid, ij[0], 5.0, counts)
    assert sorted(s1.tolist()) == [0, 1, 2, 3] and counts == {"map_nodes_started": 4}
    np.testing.assert_allclose(np.diag(filt.P)[i0 + s1], 25.0)
    assert not filt.P[np.ix_(i0 + s1, np.arange(N_X))].any()
    np.testing.assert_array_equal(ensure_nodes(filt, grid, ij[0], 5.0), s1)
    # an estimate and a correlation of node (0, 0), then a cell far east (two new nodes fit,
    # the other two replace the farthest: the west nodes (0, *), i.e. neither of (1, *))
    filt.nominal.map_bias_m[s1[0]] = 1.5
    ij2, _ = grid.corners(*_geodetic(grid, np.array([20500.0]), np.array([500.0])))
    s2 = ensure_nodes(filt, grid, ij2[0], 5.0, counts)
    assert len(set(s2.tolist())) == 4 and counts == {"map_nodes_started": 8, "map_nodes_dropped": 2}
    kept = {tuple(x) for x in filt.nominal.map_node.tolist() if x[0] != FREE}
    assert kept == {(1, 0), (1, 1), (10, 0), (11, 0), (10, 1), (11, 1)}
    assert np.all(node_slots(filt.nominal, ij2[0]) == s2)
    assert filt.active[i0:i0 + 6].all()


def test_corrected_map_subtracts_the_field():
    grid = _grid()
    nodes = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])
    nom = Nominal(NavState(LAT0, LON0, 4000.0, np.zeros(3), np.array([1.0, 0, 0, 0])), earth.WGS84,
                  map_bias_m=np.array([4.0, 4.0, 4.0, 4.0]), map_node=nodes)

    class Flat:
        def height_m(self, lat, lon):
            return np.full(np.shape(lat), 300.0)

        def slope(self, lat, lon):
            return np.zeros(np.shape(lat)), np.zeros(np.shape(lat))

    lat, lon = _geodetic(grid, np.array([1000.0]), np.array([1000.0]))
    # equal node values: the field at the cell centre is 4 * sum(w) = 4 * 4 * 0.5 = 8 (w = 1/2 each)
    np.testing.assert_allclose(CorrectedMap(Flat(), nom, grid).height_m(lat, lon), 300.0 - 8.0)
