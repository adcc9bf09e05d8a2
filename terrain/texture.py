"""Texture of a terrain tile: land-cover colours, per-texel detail, baked hill-shade.

The texture is rendered flat (unlit), so the relief's shading is baked in: Lambert
shading of the heightfield under a sun at azimuth 315 deg (north-west) and elevation
45 deg, mixed 45 % into the albedo. Water and forest are deliberately poor in features
(uniform colour, faint low-contrast texture): they are the seed's weak case for Harris.

Image layout: row 0 is the tile's north edge (largest plane y), column 0 its west edge;
texel (r, c) is centred at ``x = x0 + (c + 0.5) texel``, ``y = y0 + size - (r + 0.5) texel``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from oins.terrain import landcover as lc
from oins.terrain import noise

SUN_AZIMUTH_RAD = math.radians(315.0)
SUN_ELEVATION_RAD = math.radians(45.0)
HILLSHADE_WEIGHT = 0.45
#: Coarse-grid spacing for the smooth fields: 4 texels, within 16..32 m (never finer than a texel).
_COARSE_MIN_M = 16.0
_COARSE_MAX_M = 32.0

WATER_RGB = np.array([38.0, 60.0, 78.0])
FOREST_RGB = np.array([40.0, 60.0, 32.0])
SNOW_RGB = np.array([232.0, 236.0, 240.0])
ROAD_RGB = np.array([72.0, 72.0, 74.0])  # asphalt
ROAD_EDGE_RGB = np.array([150.0, 146.0, 132.0])  # gravel shoulders
STREET_RGB = np.array([128.0, 124.0, 116.0])
GARDEN_RGB = np.array([92.0, 108.0, 64.0])
TRACK_RGB = np.array([150.0, 140.0, 110.0])
ROOF_RGB = np.array([[158.0, 72.0, 52.0], [118.0, 58.0, 48.0], [150.0, 150.0, 150.0], [96.0, 88.0, 84.0]])
FIELD_RGB = np.array(
    [
        [170.0, 156.0, 88.0],  # ripe wheat
        [104.0, 128.0, 54.0],  # green crop
        [118.0, 92.0, 66.0],  # ploughed
        [182.0, 170.0, 120.0],  # stubble
        [88.0, 116.0, 58.0],  # meadow
        [140.0, 136.0, 70.0],  # rape / mixed
        [132.0, 110.0, 80.0],  # bare soil
        [76.0, 104.0, 48.0],  # pasture
    ]
)


def hillshade(h_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Lambert shade in [0, 1] of a height grid (rows = north to south, columns = west to east)."""
    dzdy_rows, dzdx = np.gradient(h_m, spacing_m)
    dzdy = -dzdy_rows  # rows run southwards
    nx, ny, nz = -dzdx, -dzdy, np.ones_like(h_m)
    norm = np.sqrt(nx * nx + ny * ny + 1.0)
    se = math.cos(SUN_ELEVATION_RAD)
    sx = se * math.sin(SUN_AZIMUTH_RAD)
    sy = se * math.cos(SUN_AZIMUTH_RAD)
    sz = math.sin(SUN_ELEVATION_RAD)
    return np.clip((nx * sx + ny * sy + nz * sz) / norm, 0.0, 1.0)


def _upsample(field: np.ndarray, mapx: np.ndarray, mapy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a coarse float field at fractional (column, row) maps."""
    f = np.where(np.isfinite(field), field, np.sign(field) * 1e30).astype(np.float32)
    return cv2.remap(f, mapx, mapy, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)


def build_texture(heightfield, seed: int, config, x0: float, y0: float, size_m: float, texel_m: float,
                  water: bool = True, baked_shade: bool = True):
    """Colour texture and class map of one tile.

    Parameters
    ----------
    heightfield : object with ``evaluate(x, y)`` (see :class:`oins.terrain.heightfield.ProceduralHeightfield`)
        or ``height_m(x, y)`` only (then no water).
    seed : int
    config : TerrainConfig
    x0, y0 : float
        South-west corner of the tile in the terrain plane, m.
    size_m, texel_m : float
        Tile edge and texel size, m.
    baked_shade : bool
        Bake the fixed hill-shade in (False: the albedo alone, for a renderer that lights the ground).

    Returns
    -------
    rgb : (n, n, 3) uint8, class_map : (n, n) uint8 (codes of :mod:`oins.terrain.landcover`)
    """
    n = int(round(size_m / texel_m))
    # the smooth fields (relief wavelengths >= 190 m, masks, signed distances) need no finer grid
    coarse = max(min(max(4.0 * texel_m, _COARSE_MIN_M), _COARSE_MAX_M), texel_m)
    nc = int(math.ceil(size_m / coarse)) + 3
    # coarse grid: columns eastwards from x0 - coarse, rows southwards from y0 + size + coarse
    cxs = x0 - coarse + coarse * np.arange(nc)
    cys = y0 + size_m + coarse - coarse * np.arange(nc)
    CX, CY = np.meshgrid(cxs, cys)
    if hasattr(heightfield, "evaluate"):
        fields = heightfield.evaluate(CX, CY)
    else:
        h = heightfield.height_m(CX, CY)
        fields = {"h_m": h, "relief": np.clip((h - h.min()) / max(float(np.ptp(h)), 1.0), 0, 1),
                  "lake_v": np.full(h.shape, np.inf), "river_d": np.full(h.shape, np.inf)}
    sm = lc.smooth_fields(CX, CY, seed, fields["relief"], config.forest_fraction, config.village_fraction,
                          getattr(heightfield, "cover", None))
    shade_c = hillshade(fields["h_m"], coarse)

    # texel centres and their fractional coarse-grid coordinates
    tx = x0 + (np.arange(n) + 0.5) * texel_m
    ty = y0 + size_m - (np.arange(n) + 0.5) * texel_m
    X, Y = np.meshgrid(tx, ty)
    mapx = ((X - cxs[0]) / coarse).astype(np.float32)
    mapy = ((cys[0] - Y) / coarse).astype(np.float32)

    def up(a):
        return _upsample(a, mapx, mapy)

    # a medium grid (>= 4 m) for the fine noise: its smallest wavelength is 10 m
    mid = max(texel_m, 4.0)
    if mid > texel_m:
        nm = int(math.ceil(size_m / mid)) + 3
        mxs = x0 - mid + mid * np.arange(nm)
        mys = y0 + size_m + mid - mid * np.arange(nm)
        MX, MY = np.meshgrid(mxs, mys)
        mmapx = ((X - mxs[0]) / mid).astype(np.float32)
        mmapy = ((mys[0] - Y) / mid).astype(np.float32)

        def fine(s_, wl, octs):
            return _upsample(noise.fbm(MX, MY, s_, wl, octaves=octs), mmapx, mmapy)
    else:
        def fine(s_, wl, octs):
            return noise.fbm(X, Y, s_, wl, octaves=octs)

    h_t = up(fields["h_m"])
    shade = up(shade_c)
    lake = up(fields["lake_v"]) < 0 if water else np.zeros(X.shape, bool)
    river = np.abs(up(fields["river_d"])) < 0.5 * config.river_width_m if water else np.zeros(X.shape, bool)
    forest = up(sm["forest_v"]) > 0
    village = up(sm["village_v"]) > 0
    half_road = 0.5 * config.road_width_m
    da = np.abs(up(sm["road_a_d"]))
    db = np.abs(up(sm["road_b_d"]))
    road = (da < half_road) | (db < half_road * 0.8)
    shoulder = ((da < half_road + 2.5) | (db < half_road * 0.8 + 2.0)) & ~road
    # roads stop at forests only for the minor network; villages sit on both
    waterm = lake | river

    rgb = np.empty(X.shape + (3,), dtype=np.float64)
    cls = np.full(X.shape, lc.FIELD, dtype=np.uint8)

    # fields: Voronoi parcels, per-parcel colour, brightness and ploughing stripes
    pid, border = lc.parcels(X, Y, seed, float(tx[0]), float(ty[-1]), float(tx[-1]), float(ty[0]))
    pal = (pid & np.uint64(7)).astype(np.intp)
    bright = 0.86 + 0.28 * ((pid >> np.uint64(8)) & np.uint64(255)).astype(np.float64) / 255.0
    ang = ((pid >> np.uint64(16)) & np.uint64(1023)).astype(np.float64) * (math.pi / 1024.0)
    period = 7.0 + 9.0 * ((pid >> np.uint64(26)) & np.uint64(255)).astype(np.float64) / 255.0
    stripe_amp = 0.10 * (((pid >> np.uint64(34)) & np.uint64(3)) != 0)
    proj = X * np.cos(ang) + Y * np.sin(ang)
    stripes = 1.0 + stripe_amp * np.sin((2.0 * math.pi) * proj / period)
    # half of the parcels are cut into long strips (60..140 m wide) along the ploughing direction
    split = ((pid >> np.uint64(40)) & np.uint64(1)) == 0
    width = 60.0 + 80.0 * ((pid >> np.uint64(44)) & np.uint64(255)).astype(np.float64) / 255.0
    strip = np.floor(proj / width).astype(np.int64)
    sub = lc.noise.hash_cells(strip, (pid >> np.uint64(1)).astype(np.int64), seed + 211)
    pal = np.where(split, (sub & np.uint64(7)).astype(np.intp), pal)
    bright = np.where(split, 0.86 + 0.28 * ((sub >> np.uint64(8)) & np.uint64(255)).astype(np.float64) / 255.0,
                      bright)
    rgb[:] = FIELD_RGB[pal] * (bright * stripes)[..., None]
    track = (border < 2.0) | (split & (proj - strip * width < 1.5))
    rgb[track] = TRACK_RGB

    # forest: dark, faint canopy texture
    # faint crowns, and smooth stands of lighter / darker trees (no corners either way)
    canopy = (1.0 + 0.05 * fine(seed + 401, 24.0, 2)) * (1.0 + 0.12 * up(sm["stand"]))
    fmask = forest & ~village
    rgb[fmask] = FOREST_RGB * canopy[fmask][:, None]
    cls[fmask] = lc.FOREST

    # villages: gardens, streets, houses
    vmask = village & ~waterm
    if vmask.any():
        hs, roof, street, rshade = lc.houses(X[vmask], Y[vmask], seed)
        col = np.tile(GARDEN_RGB, (hs.size, 1))
        col[street] = STREET_RGB
        col[hs] = ROOF_RGB[roof[hs]] * rshade[hs][:, None]
        rgb[vmask] = col
        cls[vmask] = lc.VILLAGE

    # roads on land
    rgb[shoulder & ~waterm & ~village] = ROAD_EDGE_RGB
    rmask = road & ~waterm
    rgb[rmask] = ROAD_RGB
    cls[rmask] = lc.ROAD

    # snow above the snow line
    if config.snow_line_m > 0:
        smask = (h_t > config.snow_line_m) & ~waterm
        rgb[smask] = SNOW_RGB
        cls[smask] = lc.SNOW

    # fine detail on land (texture at the ground sample distance), then hill-shade
    land = ~waterm
    detail = 1.0 + 0.07 * fine(seed + 409, 40.0, 3)
    lit = (1.0 - HILLSHADE_WEIGHT) + HILLSHADE_WEIGHT * shade / math.sin(SUN_ELEVATION_RAD) if baked_shade else 1.0
    factor = np.where(land, detail * lit, 1.0)
    rgb *= factor[..., None]

    # water: uniform, a faint very smooth ripple (feature-poor)
    if waterm.any():
        ripple = 1.0 + 0.015 * noise.fbm(X[waterm], Y[waterm], seed + 419, 300.0, octaves=2)
        rgb[waterm] = WATER_RGB * ripple[:, None]
        cls[waterm] = lc.WATER
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), cls
