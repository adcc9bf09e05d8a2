"""Sunlight on the terrain at render time: shading from the vertex normals, cast shadows of the
relief, sky light; one multiplier per mesh vertex (drawn by OpenGL as the vertex colour that
multiplies the albedo texture, interpolated across each triangle).

Per tile, on the tile's vertex grid (``[terrain] mesh_spacing_m``):

- normals from central differences of the vertex heights, with the neighbours' edge vertices
  (so the shading is seamless across tile edges);
- the sun's direction at the tile centre (:mod:`oins.render.sun`) turned into the terrain
  plane's axes (the transverse Mercator grid's north differs from true north by the meridian
  convergence);
- cast shadows: from each vertex, the terrain is sampled towards the sun every mesh spacing
  up to ``[light] shadow_range_m`` (or as far as the highest possible ground can cast a
  shadow: base + relief of procedural terrain), over a mosaic of the tiles on the sun's side; the highest horizon angle seen decides the light, with a
  penumbra as wide as the sun's disc (0.53 deg);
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

#: Vertex multiplier of flat ground in full sun (headroom for sunlit slopes in the 8-bit frame buffer).
RENDER_HEADROOM = 0.75
#: Angular diameter of the sun, rad (the penumbra's width).
SUN_DISC_RAD = math.radians(0.53)


@dataclass(frozen=True)
class TileLight:
    """The light on one tile.

    Attributes
    ----------
    multiplier : (V,) float32 vertex colour multiplier (vertex order of the tile)
    sun_az_rad, sun_el_rad : the sun seen from the tile centre (azimuth from true north)
    E_b, E_d : direct normal and diffuse horizontal irradiance (relative to the top of the atmosphere)
    """

    multiplier: np.ndarray
    sun_az_rad: float
    sun_el_rad: float
    E_b: float
    E_d: float

    @property
    def E_h(self) -> float:
        """Irradiance of flat ground in full sun (relative)."""
        return self.E_b * max(math.sin(self.sun_el_rad), 0.0) + self.E_d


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
    out[0, :] = terrain.height_m(xs, np.full(cols, ys[0]))
    out[-1, :] = terrain.height_m(xs, np.full(cols, ys[-1]))
    out[:, 0] = terrain.height_m(np.full(rows, xs[0]), ys)
    out[:, -1] = terrain.height_m(np.full(rows, xs[-1]), ys)
    return out


def height_ceiling_m(terrain) -> float:
    """An upper bound of the terrain's heights, m (procedural: base + relief; a DEM: none)."""
    cfg = terrain.config
    return cfg.base_height_m + cfg.relief_m if cfg.source == "procedural" else math.inf


def tile_light(terrain, tile, when_utc, config) -> TileLight:
    """The light of ``tile`` (an :class:`oins.terrain.tiles.Tile` of ``terrain``) at the aware UTC
    datetime ``when_utc`` with the ``[light]`` settings ``config`` (:class:`oins.render.config.LightConfig`)."""
    s = terrain.config.tile_size_m
    sp = terrain.config.mesh_spacing_m
    nseg = terrain._nseg
    n = nseg + 1
    latc, lonc = terrain.plane_to_geodetic(tile.x0_m + 0.5 * s, tile.y0_m + 0.5 * s)
    latc, lonc = float(np.asarray(latc).ravel()[0]), float(np.asarray(lonc).ravel()[0])
    az, el = sun_az_el_rad(latc, lonc, when_utc)
    E_b, E_d = clear_sky_irradiance(el, config.turbidity)
    E_h = E_b * max(math.sin(el), 0.0) + E_d
    az_p = az + plane_north_angle_rad(terrain, latc, lonc)
    ce = math.cos(el)
    sun = np.array([ce * math.sin(az_p), ce * math.cos(az_p), math.sin(el)])  # plane axes
    if E_h <= 0.0:  # night: no light at all
        return TileLight(np.zeros(len(tile.h_m), np.float32), az, el, E_b, E_d)

    # a mosaic wide enough for the normals (one vertex around) and the shadows (towards the sun)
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
    r0 = (iy - iy0) * nseg + 1
    c0 = (ix - ix0) * nseg + 1
    h = H[r0:r0 + n, c0:c0 + n]
    dzdx = (H[r0:r0 + n, c0 + 1:c0 + n + 1] - H[r0:r0 + n, c0 - 1:c0 + n - 1]) / (2.0 * sp)
    dzdy = (H[r0 + 1:r0 + n + 1, c0:c0 + n] - H[r0 - 1:r0 + n - 1, c0:c0 + n]) / (2.0 * sp)  # rows northwards
    norm = np.sqrt(dzdx * dzdx + dzdy * dzdy + 1.0)
    nx, ny, nz = -dzdx / norm, -dzdy / norm, 1.0 / norm
    cos_i = np.maximum(nx * sun[0] + ny * sun[1] + nz * sun[2], 0.0)

    lit = np.ones_like(h)
    if reach > 0:
        # horizon angle towards the sun, sampled every mesh spacing (bilinear in the mosaic)
        k_max = int(math.ceil(min(reach, max(float(H.max()) - float(h.min()), 0.0) / math.tan(el)) / sp))
        rr, cc = np.meshgrid(np.arange(n, dtype=np.float32) + r0, np.arange(n, dtype=np.float32) + c0, indexing="ij")
        Hf = H.astype(np.float32)
        best = np.full(h.shape, -np.inf)
        for k in range(1, k_max + 1):
            d = k * sp
            hk = cv2.remap(Hf, cc + np.float32(k * ux), rr + np.float32(k * uy), cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
            np.maximum(best, (hk - h) / d, out=best)
        horizon = np.arctan(best)
        lit = np.clip(0.5 + (el - horizon) / SUN_DISC_RAD, 0.0, 1.0)
    E = E_b * cos_i * lit + E_d * 0.5 * (1.0 + nz)
    mult = (RENDER_HEADROOM * E / E_h).astype(np.float32).ravel()
    if len(tile.h_m) > n * n:  # the skirt's vertices take the light of their edge vertex
        from oins.terrain.tiles import skirt_ring

        mult = np.concatenate([mult, mult[skirt_ring(n)]])
    return TileLight(mult, az, el, E_b, E_d)
