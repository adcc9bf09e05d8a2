"""Texture of a terrain tile: land-cover colours, detail at every scale, optional baked hill-shade.

Detail at every scale: a sum of hashed-lattice noise octaves (:func:`oins.terrain.noise.pink_noise_tile`,
equal amplitude per octave from 256 m down to one texel) modulates every land class,
so rendered frames have the ``k^-2``-like power spectrum of aerial images (see
``benchmarks/realism.py``). Fields: irregular parcels (a domain-warped Voronoi partition,
split by roads, rivers and, on slopes, by contour bands; some cut into strips, some, most of
those next to villages, into small plots), tramlines along the nearest
road's direction (or across it), growth and soil variation at every scale down to a texel,
soil-moisture patches, headlands, grassland instead of crops on slopes above
:data:`CROP_MAX_SLOPE`, per-parcel borders (tracks, hedgerows or shelterbelts of trees, or
none) and single trees. Forest: a closed canopy seen at a few metres a texel, dark and of low
contrast: crowns of about one texel (7 m) packed edge to edge and faint stand-scale variation, gaps and clearings
(none in a forced forest). Water: a wind-streaked, very low-contrast wave texture. Roads cross
rivers on bridges. Villages line the roads, their streets follow the road's direction.

Shading: the renderer draws the texture flat (unlit), so by default the relief's shading
is baked in: Lambert shading of the heightfield under a sun at azimuth 315 deg
(north-west) and elevation 45 deg, mixed 45 % into the albedo (``[terrain]
bake_hillshade = false`` leaves it, and the crowns' sun-side shading, out, for a
renderer that lights the mesh itself). Water and dense forest are deliberately poor in
stable corners (low-contrast texture only): they are the seed's weak case for Harris.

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
#: Contrast of the every-scale detail on land (x its standard deviation, about 0.45), and its
#: octave gain (1 = equal amplitude per octave, the k^-2 of natural images).
DETAIL_AMP = 0.09
DETAIL_GAIN = 1.0
#: Standard deviation of :func:`lattice` (value noise, about [-1, 1]).
LATTICE_STD = 0.45
#: Contrast of the texel-scale grain on open land (soil, stubble, crop clumps, weeds, bare patches:
#: white noise, uniform in +-GRAIN_AMP, a standard deviation of 14 % from texel to texel). What a
#: square pixel integrates of the ground finer than itself; 0.08 (4.6 %) left the frames' spectrum
#: steeper than aerial images' (demo land -2.52, 0.16: -2.47, 0.24: -2.37), an upper-end figure
#: for farmland at a few metres a pixel.
GRAIN_AMP = 0.24
#: Closed canopy: crowns about ``CROWN_M`` across, packed edge to edge (:func:`packed_crowns`: one a
#: texel at 7 m, no blob of several texels for a corner detector to hold on to), of low contrast
#: (``CROWN_AMP``: the standard deviation of the canopy's brightness from crown to crown), and the
#: every-scale detail, fainter still (dense forest stays poor in stable corners).
CROWN_AMP = 0.01
CROWN_M = 7.0
CANOPY_DETAIL_AMP = 0.01
#: Fields seen at a few metres a texel (what an aerial image of farmland shows at 7 m): growth and
#: soil variation inside the parcel at every scale down to a texel (contrast, x its standard
#: deviation of about 0.45), tramlines (the sprayer's wheel tracks, every 18..36 m: a dark
#: strip ``TRAMLINE_W_M`` wide, drawn by its share of each texel), headlands (the strip along the
#: border where the machines turn, worked apart: brighter or darker) and trees: hedgerows
#: broken by gaps along some borders, and single trees or shrubs in the fields.
GROWTH_AMP = 0.2
TRAMLINE_W_M = 2.0
TRAMLINE_DARK = 0.35
HEADLAND_AMP = 0.10
#: Single field trees: one candidate per ``FIELD_TREE_CELL_M`` cell, present with this probability.
FIELD_TREE_CELL_M = 60.0
FIELD_TREE_P = 0.25
#: Share of the tree-lined borders that carry a shelterbelt (the rest: a hedgerow).
SHELTERBELT_SHARE = 0.5
TREE_RGB = np.array([34.0, 50.0, 26.0])  # a crown with its own shade
#: Ground steeper than this (rise over run) carries grassland, not crops (about 8.5 deg).
CROP_MAX_SLOPE = 0.15
#: Villages lie within this distance of a road, m.
VILLAGE_ROAD_M = 220.0
#: Share of the parcels divided into small plots (:data:`oins.terrain.landcover.PLOT_CELL_M`), far
#: from and next to a village; how far round a village (in its field's units) plots are likelier.
PLOT_SHARE = 0.25
PLOT_SHARE_VILLAGE = 0.7
PLOT_VILLAGE_V = 0.12
#: Contour band of the parcels on slopes (terraces follow the contour lines), m.
PARCEL_CONTOUR_M = 40.0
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
BRIDGE_RGB = np.array([150.0, 148.0, 142.0])  # concrete deck
GAP_RGB = np.array([70.0, 84.0, 44.0])  # forest clearings (grass, shrubs)
GRASS_RGB = np.array([[96.0, 120.0, 60.0], [110.0, 124.0, 70.0], [84.0, 106.0, 54.0], [122.0, 128.0, 80.0]])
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


def hillshade_grid(h_m: np.ndarray, spacing_m: float) -> np.ndarray:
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
                  water: bool = True, hillshade: bool | None = None):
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
    hillshade : bool, optional
        Bake the hill-shade and the crowns' sun-side shading (default ``config.bake_hillshade``).

    Returns
    -------
    rgb : (n, n, 3) uint8, class_map : (n, n) uint8 (codes of :mod:`oins.terrain.landcover`)
    """
    if hillshade is None:
        hillshade = bool(getattr(config, "bake_hillshade", True))
    n = int(round(size_m / texel_m))
    y_top = y0 + size_m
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
    shade_c = hillshade_grid(fields["h_m"], coarse)
    gr, gc = np.gradient(fields["h_m"], coarse)
    slope_c = np.hypot(gr, gc)

    # texel centres and their fractional coarse-grid coordinates
    tx = x0 + (np.arange(n) + 0.5) * texel_m
    ty = y_top - (np.arange(n) + 0.5) * texel_m
    X, Y = np.meshgrid(tx, ty)
    mapx = ((X - cxs[0]) / coarse).astype(np.float32)
    mapy = ((cys[0] - Y) / coarse).astype(np.float32)

    def up(a):
        return _upsample(a, mapx, mapy)

    def pink(s_, longest, shortest=2.0 * texel_m, gain=0.95, min_texels=2.0, **kw):
        return noise.pink_noise_tile(x0, y_top, n, texel_m, s_, longest, max(shortest, min_texels * texel_m), gain,
                                     **kw)

    h_t = up(fields["h_m"])
    slope = up(slope_c)
    lake = up(fields["lake_v"]) < 0 if water else np.zeros(X.shape, bool)
    river_d = up(fields["river_d"]) if water else np.full(X.shape, np.inf)
    river = np.abs(river_d) < 0.5 * config.river_width_m
    forest = up(sm["forest_v"]) + 0.6 * np.maximum(slope - 0.35, 0.0) > 0  # the steepest ground is wooded
    half_road = 0.5 * config.road_width_m
    road_a = up(sm["road_a_d"])
    road_b = up(sm["road_b_d"])
    da, db = np.abs(road_a), np.abs(road_b)
    village = (up(sm["village_v"]) > 0) & (np.minimum(da, db) < VILLAGE_ROAD_M)
    road = (da < half_road) | (db < half_road * 0.8)
    shoulder = ((da < half_road + 2.5) | (db < half_road * 0.8 + 2.0)) & ~road
    waterm = lake | river
    detail = pink(seed + 409, 256.0, texel_m, gain=DETAIL_GAIN, min_texels=1.0)  # every scale, down to a texel
    patch = pink(seed + 421, 512.0, 24.0, gain=0.7)  # soil moisture, growth

    rgb = np.empty(X.shape + (3,), dtype=np.float64)
    cls = np.full(X.shape, lc.FIELD, dtype=np.uint8)

    # fields: irregular parcels (warped Voronoi), split by roads, rivers and contour bands on slopes
    wx = 70.0 * lattice(x0, y_top, n, texel_m, seed + 431, 260.0)
    wy = 70.0 * lattice(x0, y_top, n, texel_m, seed + 433, 260.0)
    pid, border, site, sxs, sys_ = lc.parcels(X + wx, Y + wy, seed, float(tx[0]) - 80.0, float(ty[-1]) - 80.0,
                                              float(tx[-1]) + 80.0, float(ty[0]) + 80.0)
    used = np.unique(site)
    ne_s, nn_s = np.zeros(sxs.shape), np.zeros(sxs.shape)
    ne_s[used], nn_s[used] = lc.road_normal(sxs[used], sys_[used], seed)  # road direction at each site
    sx, sy, ae, an = sxs[site], sys_[site], ne_s[site], nn_s[site]
    side = (road_a > 0).astype(np.int64) + 2 * (road_b > 0) + 4 * (river_d > 0)
    band = np.where(slope > 0.05, np.floor((h_t + 8.0 * patch) / PARCEL_CONTOUR_M).astype(np.int64), -1)
    pid = noise.hash_cells(pid.astype(np.int64), side * 100003 + band, seed + 207)
    # small plots (household plots, allotments: a finer Voronoi) in some parcels, most of those
    # round the villages: parcel sizes spread from the plots' ~55 m through strips to ~230 m
    near_village = np.clip((up(sm["village_v"]) + PLOT_VILLAGE_V) / PLOT_VILLAGE_V, 0.0, 1.0)
    plot_u = noise.hash_uniform(pid.astype(np.int64), np.zeros(pid.shape, np.int64), seed + 213)
    plots = plot_u < PLOT_SHARE + (PLOT_SHARE_VILLAGE - PLOT_SHARE) * near_village
    if plots.any():
        ppid, pborder, _, _, _ = lc.parcels((X + 0.3 * wx)[plots], (Y + 0.3 * wy)[plots], seed + 11,
                                            float(tx[0]) - 80.0, float(ty[-1]) - 80.0, float(tx[-1]) + 80.0,
                                            float(ty[0]) + 80.0, cell_m=lc.PLOT_CELL_M)
        pid[plots] = noise.hash_cells(pid[plots].astype(np.int64), ppid.astype(np.int64), seed + 215)
        border[plots] = np.minimum(border[plots], pborder)
    u8 = lambda shift: ((pid >> np.uint64(shift)) & np.uint64(255)).astype(np.float64) / 255.0  # noqa: E731
    pal = (pid & np.uint64(7)).astype(np.intp)
    bright = 0.86 + 0.28 * u8(8)
    # tramlines / ploughing along the road nearest the parcel's site (or across it), +-12 deg
    jit = (u8(16) - 0.5) * math.radians(24.0)
    across = u8(24) < 0.5
    cj, sj = np.cos(jit), np.sin(jit)
    ge, gn = ae * cj - an * sj, ae * sj + an * cj
    ge, gn = np.where(across, -gn, ge), np.where(across, ge, gn)
    proj = (X - sx) * ge + (Y - sy) * gn
    period = 8.0 + 14.0 * u8(32)
    fade = np.clip((period / texel_m - 2.0) / 2.0, 0.0, 1.0)  # no rows finer than the texels can carry
    stripe_amp = 0.11 * (u8(40) > 0.25) * fade
    stripes = 1.0 + stripe_amp * np.sin((2.0 * math.pi) * proj / period)
    # tramlines along the rows, every 18..36 m (the sprayer's boom), on most crop parcels
    tram_every = 18.0 + 6.0 * np.floor(4.0 * u8(44))
    q = np.abs(np.mod(proj, tram_every) - 0.5 * tram_every)  # distance to the tramline, m
    tram = line_share(0.5 * tram_every - q, TRAMLINE_W_M, texel_m) * ((u8(52) > 0.2) & ~plots)
    stripes = stripes * (1.0 - TRAMLINE_DARK * tram)
    # half of the parcels are cut into long strips (60..140 m wide) along the rows
    split = (u8(48) < 0.5) & ~plots
    width = 60.0 + 80.0 * u8(56)
    strip = np.floor(proj / width).astype(np.int64)
    sub = noise.hash_cells(strip, (pid >> np.uint64(1)).astype(np.int64), seed + 211)
    pal = np.where(split, (sub & np.uint64(7)).astype(np.intp), pal)
    bright = np.where(split, 0.86 + 0.28 * ((sub >> np.uint64(8)) & np.uint64(255)).astype(np.float64) / 255.0,
                      bright)
    col = FIELD_RGB[pal]
    # moisture / growth patches: darker, greener where wetter, within the parcel; the crop's growth
    # varies at every scale down to a texel (soil, water, weeds, lodging)
    col = col * (1.0 + 0.16 * patch + GROWTH_AMP * detail)[..., None] \
        + (12.0 * np.clip(patch, 0, None))[..., None] * np.array([-1, 0.6, -0.8])
    # headlands: the border strip (12..24 m) where the machines turn, worked apart
    headland = (border < 12.0 + 12.0 * u8(0)) & ~split & ~plots
    col = col * (1.0 + HEADLAND_AMP * (2.0 * u8(4) - 1.0) * headland)[..., None]
    # no crops on steep ground: grassland (with shrubs)
    steep = slope > CROP_MAX_SLOPE
    col[steep] = GRASS_RGB[(pid[steep] >> np.uint64(3) & np.uint64(3)).astype(np.intp)] * (
        1.0 + 0.10 * patch[steep])[:, None]
    stripes = np.where(steep, 1.0, stripes)
    rgb[:] = col * (bright * stripes)[..., None]
    # borders: a track, a hedge or nothing, by parcel
    style = (pid >> np.uint64(60)) & np.uint64(3)
    track_w = np.where(style == 0, 2.0, np.where(style == 1, 1.0, 0.0))
    track = ((border < track_w) | (split & (proj - strip * width < 1.2) & ~steep)) & (style != 2)
    rgb[track] = TRACK_RGB * (1.0 + 0.08 * detail[track])[:, None]
    # hedgerows: trees and shrubs 3..6 m deep along the border, broken by gaps; single trees in the fields
    # (southern steppe farmland: shelterbelts, 10..20 m strips of trees, along many parcels' borders)
    gaps = lattice(x0, y_top, n, texel_m, seed + 443, 9.0, min_texels=1.0) > -0.35
    belt = u8(12) < SHELTERBELT_SHARE
    belt_w = np.where(belt, 10.0 + 10.0 * u8(20), 3.0 + 3.0 * u8(20))
    trees = np.maximum(np.where(style == 2, line_share(border - 0.5 * belt_w, belt_w, texel_m) * (gaps | belt), 0.0),
                       lc.scattered_trees(X, Y, seed + 445, FIELD_TREE_CELL_M, FIELD_TREE_P, texel_m))
    rgb[:] = rgb * (1.0 - trees)[..., None] + trees[..., None] * TREE_RGB * (1.0 + 0.1 * detail)[..., None]

    # forest: crowns (one a texel, or a 7 m lattice on finer texels) shaded on the sun side, gaps and clearings
    fmask = forest & ~village
    if fmask.any():
        if texel_m >= 0.5 * CROWN_M:
            crown = packed_crowns(x0, y_top, n, texel_m, seed + 401)
        else:  # texels much finer than a crown: crowns of several texels (a lattice, unit deviation)
            crown = lattice(x0, y_top, n, texel_m, seed + 401, CROWN_M) / LATTICE_STD
        canopy = 1.0 + CROWN_AMP * crown + CANOPY_DETAIL_AMP * detail + 0.10 * up(sm["stand"])
        if hillshade:  # the crown's sun side (north-west) lighter, the far side darker
            ce = np.gradient(crown, axis=1)
            cn = -np.gradient(crown, axis=0)
            canopy += 0.85 * CROWN_AMP * (ce * math.sin(SUN_AZIMUTH_RAD) + cn * math.cos(SUN_AZIMUTH_RAD))
        gaps = pink(seed + 405, 180.0, 12.0, gain=0.8)
        gap = gaps > 0.75
        cover = getattr(heightfield, "cover", None)
        if cover:  # a forced forest ([[terrain.cover]]) is dense: no clearings
            gap &= ~(cover.cover_m(X, Y, "forest") > 0)
        rgb[fmask] = FOREST_RGB * canopy[fmask][:, None]
        g = fmask & gap
        rgb[g] = GAP_RGB * (1.0 + 0.12 * detail[g])[:, None]
        cls[fmask] = lc.FOREST

    # villages along the roads: gardens, streets parallel / across the road, houses fronting them
    vmask = village & ~waterm
    if vmask.any():
        hs, roof, street, rshade = lc.houses(X[vmask], Y[vmask], seed, theta="road")
        colv = GARDEN_RGB * (1.0 + 0.15 * detail[vmask])[:, None]
        colv[street] = STREET_RGB
        if not hillshade:
            rshade = np.ones_like(rshade)
        colv[hs] = ROOF_RGB[roof[hs]] * rshade[hs][:, None]
        rgb[vmask] = colv
        cls[vmask] = lc.VILLAGE

    # roads on land, and over rivers on bridges (not across lakes)
    rgb[shoulder & ~waterm & ~village] = ROAD_EDGE_RGB
    bridge = road & river & ~lake
    rmask = road & ~waterm
    rgb[rmask] = ROAD_RGB * (1.0 + 0.05 * detail[rmask])[:, None]
    rgb[bridge] = BRIDGE_RGB
    cls[rmask | bridge] = lc.ROAD

    # snow above the snow line
    if config.snow_line_m > 0:
        smask = (h_t > config.snow_line_m) & ~waterm
        rgb[smask] = SNOW_RGB * (1.0 + 0.03 * detail[smask])[:, None]
        cls[smask] = lc.SNOW

    # fine detail on land (every scale), then the hill-shade
    land = ~waterm | bridge
    grain = noise.hash_uniform(np.floor(X / texel_m).astype(np.int64), np.floor(Y / texel_m).astype(np.int64),
                               seed + 439) - 0.5
    open_land = land & (cls != lc.FOREST)
    factor = np.where(open_land, 1.0 + DETAIL_AMP * detail + GRAIN_AMP * 2.0 * grain, 1.0)
    if hillshade:
        shade = up(shade_c)
        factor = factor * np.where(land, (1.0 - HILLSHADE_WEIGHT) + HILLSHADE_WEIGHT * shade
                                   / math.sin(SUN_ELEVATION_RAD), 1.0)
    rgb *= factor[..., None]

    # water: a faint wind-streaked wave texture (feature-poor)
    wm = waterm & ~bridge
    if wm.any():
        wind = 2.0 * math.pi * float(noise.hash_uniform(np.array([seed]), np.array([17]), seed + 419)[0])
        waves = noise.pink_noise_tile(x0, y_top, n, texel_m, seed + 419, 48.0, 2.0 * texel_m, 0.8, stretch=4.0,
                                      angle_rad=wind)
        swell = 0.4 * lattice(x0, y_top, n, texel_m, seed + 423, 300.0)
        rgb[wm] = WATER_RGB * (1.0 + 0.02 * waves[wm] + 0.01 * swell[wm])[:, None]
        cls[wm] = lc.WATER
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), cls


def line_share(d_m, width_m, texel_m):
    """Share (0..1) of a texel covered by a strip ``width_m`` wide whose centre line is ``d_m`` from the
    texel's centre (arrays; a box of one texel across the strip: no staircase, no sub-texel loss)."""
    lo = np.maximum(d_m - 0.5 * texel_m, -0.5 * width_m)
    hi = np.minimum(d_m + 0.5 * texel_m, 0.5 * width_m)
    return np.clip(hi - lo, 0.0, None) / texel_m


def lattice(x0, y_top, n, texel_m, seed, wavelength_m, stretch=1.0, min_texels=2.0):
    """One value-noise octave on the tile's texel grid, float64 (see :func:`oins.terrain.noise.lattice_noise_tile`),
    its lattice never finer than ``min_texels`` texels."""
    ang = 0.61803398875 * (seed % 97)
    return noise.lattice_noise_tile(x0, y_top, n, texel_m, seed, max(wavelength_m, min_texels * texel_m), ang,
                                    stretch).astype(np.float64)


def packed_crowns(x0, y_top, n, texel_m, seed):
    """Crown pattern of a closed canopy, one crown a texel.

    A value per texel of the plane's whole texel lattice (hashed from its global indices, so
    seamless across tiles) less the mean of its 3 x 3 neighbourhood: crowns packed edge to edge,
    each crowding its neighbours, leave little variance at scales above a crown, and the pattern's
    power rises towards the texel's Nyquist frequency (a ``1 - box3`` filter of white noise), where a
    pixel's integration averages and aliases it. (A smooth 7 m value-noise lattice of about the same
    contrast left seed-male-water's forced forest 27..30 tracks seen twice at 1200 s, this 6..9:
    ``tests/terrain/test_cover.py``.)

    Parameters
    ----------
    x0, y_top : float
        West and north edges of the tile in the terrain plane, m (multiples of ``texel_m``).
    n : int
        Texels a side.
    texel_m : float
        Texel size, m.
    seed : int

    Returns
    -------
    (n, n) float64, mean 0, standard deviation about 1 (row 0 the north edge).
    """
    c0 = int(round(x0 / texel_m))
    r0 = int(round(y_top / texel_m))
    ic, ir = np.meshgrid(np.arange(c0 - 1, c0 + n + 1), np.arange(r0, r0 - n - 2, -1))
    w = (noise.hash_uniform(ic, ir, seed) - 0.5).astype(np.float32)
    hp = w - cv2.blur(w, (3, 3), borderType=cv2.BORDER_REPLICATE)
    # a uniform [-0.5, 0.5) value less its 3 x 3 mean: variance (1 / 12) (1 - 1 / 9)
    return hp[1:-1, 1:-1].astype(np.float64) / math.sqrt(8.0 / 108.0)
