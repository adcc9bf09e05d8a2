"""Land cover of the procedural terrain: where water, forest, villages, roads and field parcels are.

All functions are pure functions of plane coordinates (metres, float64) and the seed.
Smooth fields (forest, village, road signed distances) are evaluated on a coarse grid and
interpolated; sharp geometry (parcel borders, houses, stripes) is evaluated per texel.

Classes (``uint8`` codes in the class map returned by :func:`oins.terrain.texture.build_texture`):
"""

from __future__ import annotations

import math

import numpy as np

from oins.terrain import noise
from oins.terrain.heightfield import fraction_threshold

WATER, FIELD, FOREST, VILLAGE, ROAD, SNOW = 0, 1, 2, 3, 4, 5
CLASS_NAMES = {WATER: "water", FIELD: "field", FOREST: "forest", VILLAGE: "village", ROAD: "road", SNOW: "snow"}

#: Parcel (field) cell size of the jittered Voronoi grid, m.
PARCEL_CELL_M = 230.0
#: Cell of the small plots some parcels are divided into (household plots, allotments), m.
PLOT_CELL_M = 45.0
#: Village block size and house lattice, m.
VILLAGE_BLOCK_M = 240.0
HOUSE_CELL_M = 24.0
STREET_EVERY_M = 120.0
STREET_WIDTH_M = 6.0


def _signed_line_distance(f, fx, fy):
    return f / np.maximum(np.hypot(fx, fy), 1e-9)


def smooth_fields(x, y, seed: int, relief, forest_fraction: float, village_fraction: float,
                  cover=None) -> dict[str, np.ndarray]:
    """Coarse land-cover fields at plane points (float64 arrays, m).

    ``cover`` (:class:`oins.terrain.cover.ForcedCover` or None): inside its forest regions (their
    natural outlines round the boxes) the ground is forest, without villages or roads.

    Returns ``forest_v`` (forest where > 0), ``stand`` (tree-stand brightness, about +-1), ``village_v`` (village where > 0), ``road_a_d``
    and ``road_b_d`` (signed distances to two road networks, m; roads where ``|d| < w/2``).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    out = {}
    xw, yw = noise.warp(x, y, seed + 101, 1500.0, 500.0, octaves=2)
    f = noise.fbm(xw, yw, seed + 103, 2600.0, octaves=4) + 0.25 * (np.asarray(relief) - 0.3)
    out["forest_v"] = f + fraction_threshold(forest_fraction) if forest_fraction < 1.0 else np.full(x.shape, 1.0)
    if forest_fraction <= 0.0:
        out["forest_v"] = np.full(x.shape, -1.0)
    out["stand"] = noise.fbm(x, y, seed + 105, 600.0, octaves=2)
    v = noise.fbm(x, y, seed + 107, 1400.0, octaves=3)  # villages 0.3..1 km across
    out["village_v"] = v + fraction_threshold(village_fraction) if village_fraction > 0 else np.full(x.shape, -1.0)
    for key, net in (("road_a_d", 0), ("road_b_d", 1)):
        g0, gx, gy = _road_field(x, y, seed, net)
        out[key] = _signed_line_distance(g0, gx, gy)
    if cover:
        d = cover.cover_m(x, y, "forest")
        out["forest_v"] = np.maximum(out["forest_v"], d)
        out["village_v"] = np.minimum(out["village_v"], -d)
        for key in ("road_a_d", "road_b_d"):  # roads end at the region's edge
            out[key] = np.where(d > 0, np.maximum(np.abs(out[key]), d), out[key])
    return out


#: The two road networks: seed offset, wavelength and warp amplitude, m.
_ROAD_NETS = ((109, 7000.0, 300.0), (113, 11000.0, 150.0))


def _road_field(x, y, seed: int, net: int):
    """Road field of network ``net`` (roads on its zero contour) and its finite-difference gradient, per m."""
    so, wl, warp_m = _ROAD_NETS[net]
    s = seed + so
    eps = 2.0

    def g(a, b):
        aw, bw = noise.warp(a, b, s + 1, 4000.0, warp_m, octaves=2)
        return noise.fbm(aw, bw, s, wl, octaves=2)

    g0 = g(x, y)
    return g0, (g(x + eps, y) - g0) / eps, (g(x, y + eps) - g0) / eps


def road_normal(x, y, seed: int, net: int = 0):
    """Unit (east, north) normal of the main road network's lines at plane points (the road runs
    perpendicular to it), float64 arrays."""
    _, gx, gy = _road_field(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), seed, net)
    nrm = np.maximum(np.hypot(gx, gy), 1e-12)
    return gx / nrm, gy / nrm


def parcels(x, y, seed: int, x_min: float, y_min: float, x_max: float, y_max: float,
            cell_m: float = PARCEL_CELL_M):
    """Field parcels: a jittered-grid Voronoi partition of the plane.

    Parameters
    ----------
    x, y : (H, W) (or any shape) float64, plane coordinates of the texels, m.
    x_min .. y_max : bounds of the points (to gather the cell sites once).
    cell_m : the grid's cell, m (the parcels' typical size)

    Returns
    -------
    parcel_id : (H, W) uint64 hash of the parcel (stable across tiles)
    border_m : (H, W) float64, half the gap between nearest and second-nearest site
        distances, m (~distance to the parcel border)
    site : (H, W) int64 index of the parcel's site in ``site_x``, ``site_y``
    site_x, site_y : (S,) float64 plane coordinates of the sites, m
    """
    c = float(cell_m)
    i0 = int(math.floor(x_min / c)) - 2
    j0 = int(math.floor(y_min / c)) - 2
    i1 = int(math.floor(x_max / c)) + 2
    j1 = int(math.floor(y_max / c)) + 2
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="xy")
    sx = (ii + 0.1 + 0.8 * noise.hash_uniform(ii, jj, seed + 201)) * c
    sy = (jj + 0.1 + 0.8 * noise.hash_uniform(ii, jj, seed + 203)) * c
    sid = noise.hash_cells(ii, jj, seed + 205)
    ncol = sx.shape[1]
    # float32 coordinates relative to the first site cell (exact enough: < 2 km, 0.1 mm)
    ox, oy = i0 * c, j0 * c
    sxl = (sx - ox).astype(np.float32).ravel()
    syl = (sy - oy).astype(np.float32).ravel()
    xl = (x - ox).astype(np.float32)
    yl = (y - oy).astype(np.float32)
    base = (np.floor(y / c).astype(np.int64) - j0) * ncol + (np.floor(x / c).astype(np.int64) - i0)
    d1 = np.full(x.shape, np.inf, dtype=np.float32)
    d2 = np.full(x.shape, np.inf, dtype=np.float32)
    best = np.zeros(x.shape, dtype=np.int64)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            k = base + (dj * ncol + di)
            dx = xl - sxl[k]
            dy = yl - syl[k]
            d = dx * dx + dy * dy
            closer = d < d1
            d2 = np.where(closer, d1, np.minimum(d2, d))
            best = np.where(closer, k, best)
            d1 = np.where(closer, d, d1)
    border = 0.5 * (np.sqrt(d2.astype(np.float64)) - np.sqrt(d1.astype(np.float64)))
    return sid.ravel()[best], border, best, sx.ravel(), sy.ravel()


def scattered_trees(x, y, seed: int, cell_m: float, probability: float, texel_m: float) -> np.ndarray:
    """Share (0..1) of each texel covered by single trees: at most one per ``cell_m`` cell (present
    with ``probability``), its crown 5..10 m across at a hashed place inside the cell (the crown
    never leaves it), drawn by its area's share of the texel around its centre.

    ``x, y``: plane coordinates of the texel centres, m (arrays). Returns float64 of their shape."""
    ix = np.floor(x / cell_m).astype(np.int64)
    iy = np.floor(y / cell_m).astype(np.int64)
    h = noise.hash_cells(ix, iy, seed)
    u = lambda shift: ((h >> np.uint64(shift)) & np.uint64(1023)).astype(np.float64) / 1023.0  # noqa: E731
    r = 2.5 + 2.5 * u(30)
    margin = 5.0 / cell_m
    cx = (ix + margin + (1.0 - 2.0 * margin) * u(10)) * cell_m
    cy = (iy + margin + (1.0 - 2.0 * margin) * u(20)) * cell_m
    d = np.hypot(x - cx, y - cy)
    share = np.clip(0.5 + (np.maximum(r, 0.5 * texel_m) - d) / texel_m, 0.0, 1.0)
    return np.where(u(0) < probability, share * np.minimum(1.0, math.pi * r * r / (texel_m * texel_m)), 0.0)


def houses(x, y, seed: int, theta=None):
    """Houses and streets inside villages (evaluate only on village texels).

    Parameters
    ----------
    x, y : (N,) float64 plane coordinates, m.
    theta : "road" or None: the street grid of a block runs along the main road network at the
        block's centre (:func:`road_normal`), so that houses line it; None: a random angle per block.

    Returns
    -------
    house : (N,) bool, roof : (N,) int (roof colour index 0..3), street : (N,) bool,
    shade : (N,) float64 in [0, 1] (1 = sunlit roof half, 0.7 = shaded half).
    """
    bx = np.floor(x / VILLAGE_BLOCK_M).astype(np.int64)
    by = np.floor(y / VILLAGE_BLOCK_M).astype(np.int64)
    cx = (bx + 0.5) * VILLAGE_BLOCK_M
    cy = (by + 0.5) * VILLAGE_BLOCK_M
    if theta is None:
        theta = noise.hash_uniform(bx, by, seed + 301) * (0.5 * math.pi)
    else:  # one angle per block, from the road at its centre
        keys, inv = np.unique(np.stack([bx, by], 1), axis=0, return_inverse=True)
        ne, nn = road_normal((keys[:, 0] + 0.5) * VILLAGE_BLOCK_M, (keys[:, 1] + 0.5) * VILLAGE_BLOCK_M, seed)
        theta = (np.arctan2(nn, ne) + 0.5 * math.pi)[inv.ravel()]
    c, s = np.cos(theta), np.sin(theta)
    lx = c * (x - cx) + s * (y - cy) + 1000.0
    ly = -s * (x - cx) + c * (y - cy) + 1000.0
    street = (np.mod(lx, STREET_EVERY_M) < STREET_WIDTH_M) | (np.mod(ly, STREET_EVERY_M) < STREET_WIDTH_M)
    hi = np.floor(lx / HOUSE_CELL_M).astype(np.int64) + 1009 * bx
    hj = np.floor(ly / HOUSE_CELL_M).astype(np.int64) + 1013 * by
    u = noise.hash_uniform(hi, hj, seed + 303)
    w = noise.hash_uniform(hi, hj, seed + 305)
    ox = np.mod(lx, HOUSE_CELL_M) - 0.5 * HOUSE_CELL_M
    oy = np.mod(ly, HOUSE_CELL_M) - 0.5 * HOUSE_CELL_M
    half_a = 3.5 + 4.0 * w
    half_b = 3.0 + 2.5 * u
    # houses front the streets: lots within two house cells of a street
    mx = np.mod(lx - 0.5 * STREET_WIDTH_M, STREET_EVERY_M)
    my = np.mod(ly - 0.5 * STREET_WIDTH_M, STREET_EVERY_M)
    front = 0.5 * STREET_WIDTH_M + 1.5 * HOUSE_CELL_M
    near = (np.minimum(mx, STREET_EVERY_M - mx) < front) | (np.minimum(my, STREET_EVERY_M - my) < front)
    house = (u < 0.75) & near & (np.abs(ox) < half_a) & (np.abs(oy) < half_b) & ~street
    roof = (noise.hash_cells(hi, hj, seed + 307) & np.uint64(3)).astype(np.intp)
    shade = np.where(oy > 0, 1.0, 0.72)
    return house, roof, street, shade
