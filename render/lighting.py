"""Sunlight on the terrain at render time: shading from the terrain normals, cast shadows of the
relief, sky light; one multiplier per texel of the tile's albedo texture (a light map on the
texture's grid, multiplied into the albedo before upload: :func:`lit_texture`).

Per tile, on the texture's texel centres (``[terrain] texel_m``):

- heights and slopes of the cubic B-spline (C2) through the mesh's vertex heights, with the
  neighbours' vertices (so the normals vary smoothly within a mesh cell and the shading is
  seamless across tile edges). An approximating spline, not an interpolating one: the relief's
  crests are creases the 32 m lattice cannot carry, and an interpolating (Catmull-Rom) spline
  rings at them, one mesh cell apart, in the shading and in the edges of the shadows they cast
  (teeth that Harris tracked); the B-spline departs from the vertices by a sixth of their second
  difference (metres on a crest);
- the sun's direction at the tile centre (:mod:`oins.render.sun`) turned into the terrain
  plane's axes (the transverse Mercator grid's north differs from true north by the meridian
  convergence);
- cast shadows: the interpolated heights are resampled on a grid whose rows run towards the sun
  (one texel apart), over a mosaic of the tiles on the sun's side, up to ``[light]
  shadow_range_m`` beyond the tile (or as far as the highest possible ground can cast a shadow:
  base + relief of procedural terrain); along each row a running maximum of
  ``h - a tan(el)`` (``a`` the distance towards the sun) finds the ground that rises highest
  above the ray to the sun, and the horizon angle it makes decides the light, with a penumbra as
  wide as the sun's disc (0.53 deg); the light is read back at the texels bilinearly, so a
  shadow's edge is as sharp as a texel and follows the relief's contour, not the mesh;
- irradiance ``E = E_b max(n.s, 0) lit + E_d (1 + n_z) / 2`` (direct and sky light of
  :func:`oins.render.sun.clear_sky_irradiance`), divided by the flat, sunlit ground's
  ``E_h = E_b sin(el) + E_d`` and scaled by :data:`RENDER_HEADROOM` (so flat sunlit ground of
  albedo a renders as ``0.75 a``, slopes facing the sun brighter without clipping the 8-bit
  frame buffer). The sensor model recovers the radiance as ``DN / 255 / RENDER_HEADROOM * E_h``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from oins.render.sun import clear_sky_irradiance, sun_az_el_rad

#: Light-map multiplier of flat ground in full sun (headroom for sunlit slopes in the 8-bit frame buffer).
RENDER_HEADROOM = 0.75
#: Angular diameter of the sun, rad (the penumbra's width).
SUN_DISC_RAD = math.radians(0.53)
#: Height-above-the-ray of no ground at all (beyond a row's casters), m.
_LOW = -1e30


@dataclass(frozen=True)
class TileLight:
    """The light on one tile.

    Attributes
    ----------
    light_map : (n, n) float16 multiplier of the albedo texture, on its texels (row 0 = north edge)
    sun_az_rad, sun_el_rad : the sun seen from the tile centre (azimuth from true north)
    E_b, E_d : direct normal and diffuse horizontal irradiance (relative to the top of the atmosphere)
    """

    light_map: np.ndarray
    sun_az_rad: float
    sun_el_rad: float
    E_b: float
    E_d: float

    @property
    def E_h(self) -> float:
        """Irradiance of flat ground in full sun (relative)."""
        return self.E_b * max(math.sin(self.sun_el_rad), 0.0) + self.E_d


def lit_texture(albedo: np.ndarray, light_map: np.ndarray) -> tuple[np.ndarray, float]:
    """The albedo texture (n, n, 3) uint8 times its light map, as ``(texture, gain)``: the uint8
    texture holds ``albedo x light / gain`` scaled to fill the 8-bit range (``gain`` <= 1, multiplied
    back in the shader as the vertex colour). A dark tile (forest, shadows) thus keeps sub-DN
    precision: rounded at the albedo's own scale, the light map's smooth gradients left a fixed
    pattern of 1-DN contours on the ground that the exposure of a dark frame amplifies into
    trackable corners."""
    out = albedo.astype(np.float32) * np.asarray(light_map, np.float32)[..., None]
    top = float(out.max()) if out.size else 0.0
    gain = min(max(top, 1.0) / 255.0, 1.0)
    return np.clip(np.rint(out / gain), 0, 255).astype(np.uint8), gain


def plane_north_angle_rad(terrain, lat_rad: float, lon_rad: float) -> float:
    """Angle (rad, clockwise from the plane's +y) of true north in the terrain plane at a point."""
    d = 1e-6
    x0, y0 = terrain.geodetic_to_plane(np.array([lat_rad]), np.array([lon_rad]))
    x1, y1 = terrain.geodetic_to_plane(np.array([lat_rad + d]), np.array([lon_rad]))
    return float(math.atan2(float(x1[0] - x0[0]), float(y1[0] - y0[0])))


def _height_mosaic(terrain, ix0: int, ix1: int, iy0: int, iy1: int) -> np.ndarray:
    """Vertex heights (rows northwards, columns eastwards), m, of tiles ix0..ix1 x iy0..iy1, with a
    border of one vertex all round (evaluated from the height model: the neighbours' edge vertices)."""
    nseg = terrain._nseg
    n = nseg + 1
    sp = terrain.config.mesh_spacing_m
    rows, cols = (iy1 - iy0 + 1) * nseg + 3, (ix1 - ix0 + 1) * nseg + 3
    out = np.empty((rows, cols), np.float64)
    for iy in range(iy0, iy1 + 1):
        for ix in range(ix0, ix1 + 1):
            t = terrain.tile(ix, iy, texture=False)
            r0 = (iy - iy0) * nseg + 1
            c0 = (ix - ix0) * nseg + 1
            out[r0:r0 + n, c0:c0 + n] = t.h_m[:n * n].reshape(n, n)  # the grid (a skirt may follow)
    kc = np.arange(cols) + ix0 * nseg - 1
    kr = np.arange(rows) + iy0 * nseg - 1
    xs, ys = kc * sp, kr * sp  # the vertex grid's exact coordinates (as in TerrainModel.build_tile)
    # the border in one call of the height model (its cost is mostly per call)
    bx = np.concatenate([xs, xs, np.full(rows, xs[0]), np.full(rows, xs[-1])])
    by = np.concatenate([np.full(cols, ys[0]), np.full(cols, ys[-1]), ys, ys])
    hb = np.asarray(terrain.height_m(bx, by), np.float64)
    out[0, :], out[-1, :] = hb[:cols], hb[cols:2 * cols]
    out[:, 0], out[:, -1] = hb[2 * cols:2 * cols + rows], hb[2 * cols + rows:]
    return out


def cubic_weights(pos: np.ndarray, n: int, derivative: bool = False):
    """(len(pos), n) sparse matrix of uniform cubic B-spline weights (or of their derivative, per
    sample spacing) at fractional sample positions ``pos`` of a row of ``n`` samples (clamped at its
    ends): ``W @ f`` is the spline with control points ``f``, continuous to its second derivative
    (exact for linear ``f``, its slope exact for quadratic ``f``)."""
    from scipy import sparse

    pos = np.asarray(pos, np.float64)
    k = np.floor(pos).astype(np.int64)
    f = pos - k
    g = 1.0 - f
    if derivative:
        w = (-0.5 * g * g, 0.5 * (3 * f * f - 4 * f), 0.5 * (-3 * f * f + 2 * f + 1), 0.5 * f * f)
    else:
        f2, f3 = f * f, f * f * f
        w = (g * g * g / 6.0, (3 * f3 - 6 * f2 + 4) / 6.0, (-3 * f3 + 3 * f2 + 3 * f + 1) / 6.0, f3 / 6.0)
    cols = np.clip(k[:, None] + np.arange(-1, 3), 0, n - 1)
    rows = np.repeat(np.arange(len(pos)), 4)
    return sparse.csr_matrix((np.stack(w, 1).ravel(), (rows, cols.ravel())), shape=(len(pos), n))  # duplicates add


def _interpolate(H: np.ndarray, Wy, Wx) -> np.ndarray:
    """``Wy @ H @ Wx.T`` for the sparse weight matrices of :func:`cubic_weights` (dense result)."""
    return np.asarray((Wx @ np.asarray(Wy @ H).T).T)


def height_ceiling_m(terrain) -> float:
    """An upper bound of the terrain's heights, m (procedural: base + relief; a DEM: none)."""
    cfg = terrain.config
    return cfg.base_height_m + cfg.relief_m if cfg.source == "procedural" else math.inf


def _sun_lit(Hf: np.ndarray, fx0: float, fy0: float, t: float, tile_x0: float, tile_y0: float, s: float,
             ux: float, uy: float, el: float, reach: float, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    """Share of the sun's disc seen from the texel centres ``tx`` (n,) x ``ty`` (n,) (plane m) of a
    tile; ``Hf`` the heights on a lattice of spacing ``t`` (rows northwards from ``fy0``, columns
    eastwards from ``fx0``) over the tile and the ground up to ``reach`` towards the sun ``(ux, uy)``
    (horizontal unit vector) at elevation ``el``."""
    vx, vy = -uy, ux  # across the sun's rows
    cx, cy = tile_x0 + 0.5 * s, tile_y0 + 0.5 * s
    half = 0.5 * s * (abs(ux) + abs(uy))  # the tile's half extent along and across the sun's rows
    a = np.arange(-half - t, half + reach + 1.5 * t, t)  # along the rows, towards the sun
    b = np.arange(-half - t, half + 1.5 * t, t)
    A, B = np.meshgrid(a, b)
    X, Y = cx + A * ux + B * vx, cy + A * uy + B * vy
    hs = cv2.remap(Hf, ((X - fx0) / t).astype(np.float32), ((Y - fy0) / t).astype(np.float32),
                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)
    # each row's casters: no farther than reach beyond the tile's last point on that row
    inside = (X >= tile_x0 - t) & (X <= tile_x0 + s + t) & (Y >= tile_y0 - t) & (Y <= tile_y0 + s + t)
    a_end = np.where(inside, A, -np.inf).max(axis=1, keepdims=True) + reach
    tan_el = math.tan(el)
    valid = (A <= a_end)[:, ::-1]
    g = np.where(valid, hs[:, ::-1] - A[:, ::-1] * tan_el, _LOW)  # reversed: from the sun's side
    top = np.maximum.accumulate(g, axis=1)
    k = np.arange(g.shape[1])
    where = np.maximum.accumulate(np.where(g >= top, k, 0), axis=1)  # the caster of each running maximum
    above = np.full(g.shape, _LOW)  # the highest caster strictly towards the sun, and its distance
    above[:, 1:] = top[:, :-1]
    dist = np.full(g.shape, t)
    dist[:, 1:] = (k[1:] - where[:, :-1]) * t
    horizon = np.arctan(tan_el + (above - g) / dist)  # the horizon's angle (exact at the shadow's edge)
    lit = np.where(valid, np.clip(0.5 + (el - horizon) / SUN_DISC_RAD, 0.0, 1.0), 1.0)[:, ::-1].astype(np.float32)
    # back to the texels (bilinear)
    TX, TY = np.meshgrid(tx, ty)
    DX, DY = TX - cx, TY - cy
    ia = ((DX * ux + DY * uy - a[0]) / t).astype(np.float32)
    ib = ((DX * vx + DY * vy - b[0]) / t).astype(np.float32)
    return cv2.remap(lit, ia, ib, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float64)


def tile_light(terrain, tile, when_utc, config) -> TileLight:
    """The light of ``tile`` (an :class:`oins.terrain.tiles.Tile` of ``terrain``) at the aware UTC
    datetime ``when_utc`` with the ``[light]`` settings ``config`` (:class:`oins.render.config.LightConfig`),
    on the texels of the tile's texture (``terrain.texel_m``)."""
    s = terrain.config.tile_size_m
    sp = terrain.config.mesh_spacing_m
    nseg = terrain._nseg
    n = nseg + 1
    t = terrain.texel_m
    nt = int(round(s / t))
    latc, lonc = terrain.plane_to_geodetic(tile.x0_m + 0.5 * s, tile.y0_m + 0.5 * s)
    latc, lonc = float(np.asarray(latc).ravel()[0]), float(np.asarray(lonc).ravel()[0])
    az, el = sun_az_el_rad(latc, lonc, when_utc)
    E_b, E_d = clear_sky_irradiance(el, config.turbidity)
    E_h = E_b * max(math.sin(el), 0.0) + E_d
    az_p = az + plane_north_angle_rad(terrain, latc, lonc)
    ce = math.cos(el)
    sun = np.array([ce * math.sin(az_p), ce * math.cos(az_p), math.sin(el)])  # plane axes
    if E_h <= 0.0:  # night: no light at all
        return TileLight(np.zeros((nt, nt), np.float16), az, el, E_b, E_d)

    # a mosaic wide enough for the interpolation (one vertex around) and the shadows (towards the sun)
    ix, iy = tile.index
    reach = 0.0
    if E_b > 0 and el > 0:  # no shadow longer than the highest ground can cast on this tile
        reach = min(config.shadow_range_m,
                    max(height_ceiling_m(terrain) - float(tile.h_m[:n * n].min()), 0.0) / math.tan(el))
    ux, uy = (sun[0] / ce, sun[1] / ce) if ce > 1e-9 else (0.0, 0.0)  # horizontal unit vector to the sun
    dx, dy = reach * ux, reach * uy
    ix0 = ix - (int(math.ceil(-dx / s)) if dx < 0 else 0)
    ix1 = ix + (int(math.ceil(dx / s)) if dx > 0 else 0)
    iy0 = iy - (int(math.ceil(-dy / s)) if dy < 0 else 0)
    iy1 = iy + (int(math.ceil(dy / s)) if dy > 0 else 0)
    H = _height_mosaic(terrain, ix0, ix1, iy0, iy1)
    mx0, my0 = (ix0 * nseg - 1) * sp, (iy0 * nseg - 1) * sp  # plane coordinates of H[0, 0]

    # the tile's texel centres (columns eastwards, rows southwards from the north edge)
    tx = tile.x0_m + (np.arange(nt) + 0.5) * t
    ty = tile.y0_m + s - (np.arange(nt) + 0.5) * t
    px, py = (tx - mx0) / sp, (ty - my0) / sp
    Wx, Wy = cubic_weights(px, H.shape[1]), cubic_weights(py, H.shape[0])
    dzdx = _interpolate(H, Wy, cubic_weights(px, H.shape[1], derivative=True)) / sp
    dzdy = _interpolate(H, cubic_weights(py, H.shape[0], derivative=True), Wx) / sp  # northwards
    norm = np.sqrt(dzdx * dzdx + dzdy * dzdy + 1.0)
    nx, ny, nz = -dzdx / norm, -dzdy / norm, 1.0 / norm
    cos_i = np.maximum(nx * sun[0] + ny * sun[1] + nz * sun[2], 0.0)

    lit = np.ones((nt, nt))
    if reach > 0:
        # the interpolated heights on the texel lattice over the whole mosaic (rows northwards)
        fx = mx0 + sp + 0.5 * t + t * np.arange(int((H.shape[1] - 3) * sp / t))
        fy = my0 + sp + 0.5 * t + t * np.arange(int((H.shape[0] - 3) * sp / t))
        Hf = _interpolate(H, cubic_weights((fy - my0) / sp, H.shape[0]), cubic_weights((fx - mx0) / sp, H.shape[1]))
        lit = _sun_lit(Hf.astype(np.float32), fx[0], fy[0], t, tile.x0_m, tile.y0_m, s, ux, uy, el, reach, tx, ty)
    E = E_b * cos_i * lit + E_d * 0.5 * (1.0 + nz)
    return TileLight((RENDER_HEADROOM * E / E_h).astype(np.float16), az, el, E_b, E_d)
