"""Terrain tiles along the route: the terrain plane, geodetic anchoring, meshes, an LRU tile cache.

The terrain plane
    Procedural fields live on a plane: a transverse Mercator projection (pyproj, on the
    route's ellipsoid) centred on the terrain origin (``[terrain] origin_lat_deg/lon_deg``,
    default the first waypoint rounded to 0.1 deg). Plane x points east, y north, metres.
    The plane is only the domain of the noise and the tile grid: every mesh vertex is put
    at the exact geodetic latitude/longitude that the projection gives for its plane
    point, at the model height, and converted to ECEF in float64. Earth curvature is
    therefore exact across the swath (the projection's scale error only stretches the
    texture pattern, by < 1e-4 within 100 km).
Tiles
    Square cells of ``tile_size_m`` in the plane, indexed ``(ix, iy)`` (tile covers
    ``[ix s, (ix + 1) s) x [iy s, (iy + 1) s)``). A tile is a function of the seed, the
    configuration and its index only. Its vertices are stored in a local ENU frame ``t``
    at the tile centre (``origin_e_m`` ECEF float64, ``C_et`` ENU->ECEF), small enough that
    float32 in OpenGL and open3d loses < 0.2 mm.
Cache
    :class:`TerrainModel` keeps the ``max_tiles`` most recently used tiles; a 200 km route
    is never one mesh.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import pyproj

from oins import earth
from oins.errors import ValidationError
from oins.terrain.config import TerrainConfig
from oins.terrain.heightfield import ProceduralHeightfield
from oins.terrain.texture import build_texture

log = logging.getLogger(__name__)


@dataclass
class Tile:
    """One terrain tile: mesh in its local ENU frame, texture, geodetic anchoring.

    Attributes
    ----------
    index : (ix, iy)
    x0_m, y0_m, size_m : south-west corner and edge in the terrain plane, m
    origin_e_m : (3,) float64 ECEF of the tile centre at h = 0, m
    C_et : (3, 3) float64, tile frame (ENU at the centre) -> ECEF
    vertices_t_m : (V, 3) float64 vertex positions in the tile frame, m: the ``n_grid`` = n x n
        grid vertices (row-major, rows northwards), then the skirt (see :func:`skirt_faces`)
    lat_rad, lon_rad, h_m : (V,) float64 exact geodetic coordinates of the vertices (the grid's
        are on the mesh lattice at the model height; the skirt's 0.5 m outside, 2 m below)
    faces : (F, 3) int32, counter-clockwise seen from above (the grid), then the skirt's
    uv : (V, 2) float32 texture coordinates (u east, v north, 0..1; a skirt vertex takes its edge vertex's)
    n_grid : number of grid vertices (the surface; the rest is skirt)
    texture : (n, n, 3) uint8, row 0 = north edge (None until needed)
    classes : (n, n) uint8 land-cover codes (None with the texture)
    """

    index: tuple[int, int]
    x0_m: float
    y0_m: float
    size_m: float
    origin_e_m: np.ndarray
    C_et: np.ndarray
    vertices_t_m: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    texture: np.ndarray | None
    classes: np.ndarray | None
    n_grid: int = -1
    bbox_t_m: np.ndarray = field(init=False)  # (2, 3) min / max corner in the tile frame

    def __post_init__(self):
        if self.n_grid < 0:
            self.n_grid = len(self.vertices_t_m)
        self.bbox_t_m = np.stack([self.vertices_t_m.min(axis=0), self.vertices_t_m.max(axis=0)])

    def vertices_e_m(self) -> np.ndarray:
        """(V, 3) float64 ECEF vertex positions, m."""
        return self.origin_e_m + self.vertices_t_m @ self.C_et.T

    def nbytes(self) -> int:
        tex = 0 if self.texture is None else self.texture.nbytes + self.classes.nbytes
        return int(self.vertices_t_m.nbytes + self.faces.nbytes + self.uv.nbytes + tex + 3 * self.lat_rad.nbytes)


def auto_texel_m(config: TerrainConfig, camera_gsd_m: float | None) -> float:
    """Texel size, m: ``config.texel_m`` if set, else the largest divisor ``tile_size_m / k`` of the
    tile (k a multiple of 4) that is <= the camera's ground sample distance (clamped to 1..16 m),
    else 2 m. (k not a multiple of 4 gave RGB rows that are not 4-byte aligned: uploaded with
    OpenGL's default unpack alignment, the texture read past its rows, and two renders of the
    same frame differed.)

    A texel close to the pixel's footprint: a texture much finer than the pixels is averaged
    over the pixel's footprint anyway (a 4 m texture seen at 6.8 m pixels lost its fine detail
    to OpenGL's mip-map filter, slope -2.8 in the frames against -2.3 in the texture; with the
    renderer's level-of-detail bias, :data:`oins.render.renderer.TEXTURE_LOD_BIAS`, a 3.4 m
    texture gives the demo's land -2.52, as the 6.8 m one does) and costs build time (3 times).
    """
    if config.texel_m is not None:
        return float(config.texel_m)
    s = config.tile_size_m
    if camera_gsd_m is None or not camera_gsd_m > 0:
        t = 2.0
        while t > 0.25 and abs(s / t - round(s / t)) > 1e-9:
            t /= 2.0
        return t
    g = min(max(float(camera_gsd_m), 1.0), 16.0)
    k = max(8, math.ceil(s / g - 1e-9))
    k = 4 * math.ceil(k / 4)  # texture rows of a multiple of 4 bytes: OpenGL's default unpack alignment
    return s / k


#: Skirt of a tile edge: it hangs this far below the edge, m, ...
SKIRT_DROP_M = 2.0
#: ... and reaches this far outwards, under the neighbour tile, m (a 76 deg slope).
SKIRT_OUT_M = 0.5


def skirt_ring(n: int) -> np.ndarray:
    """Indices of the boundary vertices of an n x n grid, counter-clockwise seen from above
    (south edge eastwards, east edge northwards, north edge westwards, west edge southwards)."""
    k = np.arange(n - 1)
    south = k
    east = (n - 1) + k * n
    north = n * n - 1 - k
    west = (n - 1 - k) * n
    return np.concatenate([south, east, north, west]).astype(np.int64)


def skirt_outward(n: int) -> np.ndarray:
    """(4 (n - 1), 2) outward directions (plane x east, y north) of the ring of :func:`skirt_ring`:
    the edge normal, the sum of both normals at the corners."""
    out = np.zeros((4 * (n - 1), 2))
    m = n - 1
    out[:m] += (0.0, -1.0)
    out[m:2 * m] += (1.0, 0.0)
    out[2 * m:3 * m] += (0.0, 1.0)
    out[3 * m:] += (-1.0, 0.0)
    out[[0, m, 2 * m, 3 * m]] += [(-1.0, 0.0), (0.0, -1.0), (1.0, 0.0), (0.0, 1.0)]  # corners: both normals
    return out


def skirt_faces(n: int) -> np.ndarray:
    """Triangles of the skirt strip: ring vertex i (grid index ``skirt_ring(n)[i]``) and its
    skirt vertex ``n * n + i``; the upper (outer) side is the front face."""
    ring = skirt_ring(n)
    m = len(ring)
    i = np.arange(m)
    j = (i + 1) % m
    top_i, top_j = ring[i], ring[j]
    bot_i, bot_j = n * n + i, n * n + j
    # the ring runs counter-clockwise seen from above; the strip's upper side faces up and out
    return np.concatenate([np.stack([top_i, bot_i, bot_j], 1), np.stack([top_i, bot_j, top_j], 1)]).astype(np.int32)


def ground_height_range_m(config: TerrainConfig) -> tuple[float, float]:
    """Lowest and highest ground height above the ellipsoid, m, of a ``[terrain]`` section: the
    DEM's real range (with the geoid, read once per file) for ``source = "dem"``, else
    ``base_height_m .. base_height_m + relief_m`` (also for a DEM that cannot be read)."""
    if config.source == "dem":
        from oins.errors import OinsError
        from oins.terrain.dem import dem_height_range_m

        try:
            lo, hi = dem_height_range_m(config.dem_path, config.dem_crs, config.dem_vertical)
            return min(lo, config.base_height_m), max(hi, config.base_height_m)
        except (OinsError, OSError):  # an unreadable DEM is refused by the preflight (scenarios.preflight), by name
            pass
    return config.base_height_m, config.base_height_m + config.relief_m


def grid_faces(n: int) -> np.ndarray:
    """Triangles of an n x n vertex grid (row-major, rows northwards, columns eastwards), CCW from above."""
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    v00 = (r * n + c).ravel()
    v10 = v00 + 1
    v01 = v00 + n
    v11 = v01 + 1
    return np.concatenate([np.stack([v00, v10, v11], 1), np.stack([v00, v11, v01], 1)]).astype(np.int32)


class TerrainModel:
    """The terrain of a scenario: plane projection, height model, texture, tile cache.

    Parameters
    ----------
    config : TerrainConfig
    seed : int
        Terrain seed (``[terrain] seed``, else the scenario file's ``seed``: see :meth:`from_scenario`).
    ellipsoid : oins.earth.Ellipsoid
    origin_lat_rad, origin_lon_rad : float
        Centre of the terrain plane.
    """

    def __init__(self, config: TerrainConfig, seed: int, ellipsoid: earth.Ellipsoid = earth.WGS84,
                 origin_lat_rad: float = math.radians(45.0), origin_lon_rad: float = math.radians(45.0),
                 camera_gsd_m: float | None = None, tile_cache="auto"):
        self.config = config
        self.texel_m = auto_texel_m(config, camera_gsd_m)
        self.seed = int(seed)
        self.ellipsoid = ellipsoid
        self.origin_lat_rad = float(origin_lat_rad)
        self.origin_lon_rad = float(origin_lon_rad)
        geod = f"+a={ellipsoid.a_m!r} +rf={1.0 / ellipsoid.f!r}"
        tmerc = pyproj.CRS.from_proj4(
            f"+proj=tmerc +lat_0={math.degrees(origin_lat_rad)!r} +lon_0={math.degrees(origin_lon_rad)!r} "
            f"+k=1 +x_0=0 +y_0=0 {geod} +units=m +no_defs")
        lonlat = pyproj.CRS.from_proj4(f"+proj=longlat {geod} +no_defs")
        self._fwd = pyproj.Transformer.from_crs(lonlat, tmerc, always_xy=True)
        self._inv = pyproj.Transformer.from_crs(tmerc, lonlat, always_xy=True)
        self.lonlat_crs = lonlat
        self.dem = None
        self.orthophoto = None
        if config.source == "dem":
            from oins.terrain.dem import DemHeightfield, load_dem

            self.dem = load_dem(config.dem_path, crs=config.dem_crs)
            self.heightfield = DemHeightfield(self.dem, self, fallback_m=config.base_height_m,
                                              vertical=config.dem_vertical)
            lo, hi = self.heightfield.height_range_m()
            self.height_range_m = (min(lo, config.base_height_m), max(hi, config.base_height_m))
            self._water = False
        else:
            from oins.terrain.cover import ForcedCover

            cover = ForcedCover(config.cover, self.geodetic_to_plane, self.seed) if config.cover else None
            self.heightfield = ProceduralHeightfield(self.seed, config, cover=cover)
            self.height_range_m = (config.base_height_m, config.base_height_m + config.relief_m)
            self._water = True
        if config.orthophoto_path:
            from oins.terrain.dem import load_orthophoto

            self.orthophoto = load_orthophoto(config.orthophoto_path)
            from oins.terrain.dem import check_orthophoto_resolution

            msg = check_orthophoto_resolution(self.orthophoto, camera_gsd_m)
            if msg:
                log.warning(msg)
        self._tiles: OrderedDict[tuple[int, int], Tile] = OrderedDict()
        self._tiles_lock = threading.RLock()  # the renderer's thread and the ray caster share the tiles
        self.tiles_built = 0
        self.tiles_evicted = 0
        self._nseg = int(round(config.tile_size_m / config.mesh_spacing_m))
        #: bake the fixed hill-shade into the texture (``[terrain] bake_hillshade``; the renderer turns
        #: it off when it lights the ground itself)
        self.baked_hillshade = bool(config.bake_hillshade)
        # textures on disk (oins.terrain.tilecache): "auto" = $OINS_TILE_CACHE / ~/.cache/oins/tiles
        from oins.terrain.tilecache import TileCache, resolve_tile_cache_dir, terrain_key_material

        root = resolve_tile_cache_dir() if isinstance(tile_cache, str) and tile_cache == "auto" else tile_cache
        self.tile_cache = None if root is None else TileCache(root, terrain_key_material(self))

    @classmethod
    def from_scenario(cls, scenario, camera_gsd_m: float | None = None, tile_cache="auto") -> "TerrainModel":
        """The terrain of a scenario (``scenario.terrain``, default section if absent).

        Its seed is ``[terrain] seed``, else the scenario file's ``seed`` key: never the run's
        seed (``oins fly --seed``), which draws the sensor noise, so that runs over seeds fly
        over the same ground (and share cached frames). ``camera_gsd_m`` (ground sample distance of the camera at the flight height) sets the
        texel size when ``[terrain] texel_m`` is not given (see :func:`auto_texel_m`). ``tile_cache``:
        a folder for :class:`oins.terrain.tilecache.TileCache`, None (no disk cache) or "auto"
        (``$OINS_TILE_CACHE``, else ``~/.cache/oins/tiles``).
        """
        cfg = getattr(scenario, "terrain", None) or TerrainConfig()
        tseed = cfg.seed if cfg.seed is not None else scenario.seed
        ell = earth.get_ellipsoid(scenario.route.ellipsoid)
        if cfg.origin_lat_deg is not None:
            lat0, lon0 = cfg.origin_lat_deg, cfg.origin_lon_deg
        else:
            w = scenario.route.waypoints[0]
            lat0, lon0 = round(w.lat_deg, 1), round(w.lon_deg, 1)
        return cls(cfg, tseed, ell, math.radians(lat0), math.radians(lon0), camera_gsd_m=camera_gsd_m,
                   tile_cache=tile_cache)

    # -- plane <-> geodetic -----------------------------------------------------------------
    def plane_to_geodetic(self, x_m, y_m):
        """Terrain-plane points (m) to geodetic (lat_rad, lon_rad) arrays."""
        lon, lat = self._inv.transform(np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64))
        return np.radians(lat), np.radians(lon)

    def geodetic_to_plane(self, lat_rad, lon_rad):
        """Geodetic (rad) to terrain-plane (x_m, y_m) arrays."""
        x, y = self._fwd.transform(np.degrees(np.asarray(lon_rad, dtype=np.float64)),
                                   np.degrees(np.asarray(lat_rad, dtype=np.float64)))
        return np.asarray(x), np.asarray(y)

    def height_m(self, x_m, y_m) -> np.ndarray:
        """Model height above the ellipsoid at plane points, m (float64)."""
        return self.heightfield.height_m(np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64))

    def height_at(self, lat_rad, lon_rad) -> np.ndarray:
        """Model height above the ellipsoid at geodetic points, m (the analytic surface, not the mesh)."""
        return self.height_m(*self.geodetic_to_plane(lat_rad, lon_rad))

    def land_cover_at(self, lat_rad, lon_rad) -> np.ndarray:
        """Land-cover codes (uint8, :mod:`oins.terrain.landcover`) at geodetic points: the texel of
        the tile's class map that contains each point (tiles are built if needed)."""
        lat = np.atleast_1d(np.asarray(lat_rad, dtype=np.float64))
        lon = np.atleast_1d(np.asarray(lon_rad, dtype=np.float64))
        x, y = self.geodetic_to_plane(lat, lon)
        ix, iy = self.tile_index(x, y)
        out = np.zeros(x.shape, dtype=np.uint8)
        for key in set(zip(ix.tolist(), iy.tolist())):
            sel = (ix == key[0]) & (iy == key[1])
            t = self.tile(*key)
            n = t.classes.shape[0]
            c = np.clip(((x[sel] - t.x0_m) / self.texel_m).astype(np.int64), 0, n - 1)
            r = np.clip(((t.y0_m + t.size_m - y[sel]) / self.texel_m).astype(np.int64), 0, n - 1)
            out[sel] = t.classes[r, c]
        return out

    # -- tiles --------------------------------------------------------------------------------
    def tile_index(self, x_m, y_m):
        """Tile indices ``(ix, iy)`` (int arrays) of plane points."""
        s = self.config.tile_size_m
        return np.floor(np.asarray(x_m) / s).astype(np.int64), np.floor(np.asarray(y_m) / s).astype(np.int64)

    def cached_indices(self) -> list[tuple[int, int]]:
        return list(self._tiles.keys())

    def tile(self, ix: int, iy: int, texture: bool = True) -> Tile:
        """The tile ``(ix, iy)``, built on first use, kept in the LRU cache.

        ``texture=False`` skips the texture (ray casting needs only the mesh); it is built
        when a later call asks for it. Thread-safe (one tile is built at a time).
        """
        key = (int(ix), int(iy))
        with self._tiles_lock:
            t = self._tiles.get(key)
            if t is not None:
                self._tiles.move_to_end(key)
                if texture and t.texture is None:
                    t.texture, t.classes = self.build_texture(*key)
                return t
            t = self.build_tile(*key, texture=texture)
            self._tiles[key] = t
            self.tiles_built += 1
            while len(self._tiles) > self.config.max_tiles:
                self._tiles.popitem(last=False)
                self.tiles_evicted += 1
            return t

    def build_texture(self, ix: int, iy: int):
        """Texture (n, n, 3) uint8 and class map (n, n) uint8 of tile ``(ix, iy)`` (from the disk
        cache :attr:`tile_cache` when it holds them)."""
        if self.tile_cache is not None:
            got = self.tile_cache.get((ix, iy), self._texture_kind())
            if got is not None:
                return got["texture"], got["classes"]
        s = self.config.tile_size_m
        x0, y0 = ix * s, iy * s
        rgb, cls = build_texture(self.heightfield, self.seed, self.config, x0, y0, s, self.texel_m, water=self._water,
                                 hillshade=self.baked_hillshade)
        if self.orthophoto is not None:
            from oins.terrain.dem import drape_orthophoto

            drape_orthophoto(rgb, self.orthophoto, self, x0, y0, s, self.texel_m)
        if self.tile_cache is not None:
            self.tile_cache.put((ix, iy), self._texture_kind(), {"texture": rgb, "classes": cls})
        return rgb, cls

    def _texture_kind(self) -> str:
        """Disk-cache name of a tile's texture: with or without the baked hill-shade (the renderer
        switches it after the terrain's key material was taken)."""
        return "texture" if self.baked_hillshade else "texture-albedo"

    def build_tile(self, ix: int, iy: int, texture: bool = True) -> Tile:
        """Build tile ``(ix, iy)`` (no caching)."""
        cfg = self.config
        s = cfg.tile_size_m
        n = self._nseg + 1
        sp = cfg.mesh_spacing_m
        x0 = ix * s
        y0 = iy * s
        k = np.arange(n, dtype=np.int64)
        xs = (ix * self._nseg + k) * sp  # exact on shared edges
        ys = (iy * self._nseg + k) * sp
        X, Y = np.meshgrid(xs.astype(np.float64), ys.astype(np.float64))  # rows northwards
        X = X.ravel()
        Y = Y.ravel()
        h = self.height_m(X, Y)
        uv = np.stack([(X - x0) / s, (Y - y0) / s], axis=1).astype(np.float32)
        # the skirt: a strip from the boundary ring outwards and down, under the neighbours (it
        # closes the sub-pixel cracks between tiles drawn with different float32 model matrices)
        ring = skirt_ring(n)
        out = skirt_outward(n)
        X = np.concatenate([X, X[ring] + SKIRT_OUT_M * out[:, 0]])
        Y = np.concatenate([Y, Y[ring] + SKIRT_OUT_M * out[:, 1]])
        h = np.concatenate([h, h[ring] - SKIRT_DROP_M])
        uv = np.concatenate([uv, uv[ring]])
        faces = np.concatenate([grid_faces(n), skirt_faces(n)])
        lat, lon = self.plane_to_geodetic(X, Y)
        xe, ye, ze = earth.geodetic_to_ecef(lat, lon, h, self.ellipsoid)
        latc, lonc = self.plane_to_geodetic(x0 + 0.5 * s, y0 + 0.5 * s)
        origin = np.array(earth.geodetic_to_ecef(latc, lonc, 0.0, self.ellipsoid), dtype=np.float64)
        C_et = earth.C_en(float(latc), float(lonc))
        local = (np.stack([xe, ye, ze], axis=1) - origin) @ C_et
        rgb, cls = self.build_texture(ix, iy) if texture else (None, None)
        log.debug("built tile %s", (ix, iy))
        return Tile((ix, iy), float(x0), float(y0), float(s), origin, C_et, local, lat, lon, h, faces, uv,
                    rgb, cls, n_grid=n * n)

    # -- which tiles a camera sees -----------------------------------------------------------
    def view_footprint_plane(self, cam_pos_e_m, C_ec, camera, max_range_m: float | None = None):
        """Plane bounding box ``(x_min, x_max, y_min, y_max)`` of the ground a camera can see, m.

        Rays through 9 points along each image edge are intersected with horizontal planes
        at the lowest and highest terrain heights (at the nadir point's tangent plane);
        rays that miss are clipped at ``max_range_m`` (default 8 x height above ground).
        A margin of one mesh cell plus the curvature drop is added.
        """
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        lat, lon, hc = earth.ecef_to_geodetic(*cam, ellipsoid=self.ellipsoid)
        C_en = earth.C_en(float(lat), float(lon))
        up = C_en[:, 2]
        w, hgt = camera.width_px, camera.height_px
        t = np.linspace(0.0, 1.0, 9)
        us = np.concatenate([t * w, np.full(9, w), (1 - t) * w, np.zeros(9)]) - 0.5
        vs = np.concatenate([np.zeros(9), t * hgt, np.full(9, hgt), (1 - t) * hgt]) - 0.5
        d_c = camera.pixel_rays(np.stack([us, vs], axis=1))
        d_e = d_c @ np.asarray(C_ec, dtype=np.float64).T
        h_lo, h_hi = self.height_range_m
        agl = max(float(hc) - h_lo, 1.0)
        rmax = max_range_m if max_range_m is not None else 8.0 * agl
        pts = [cam - up * (float(hc) - 0.5 * (h_lo + h_hi))]
        down = -(d_e @ up)
        for h in (h_lo, h_hi):
            drop = float(hc) - h
            with np.errstate(divide="ignore", invalid="ignore"):
                rng = np.where(down > 1e-6, drop / down, np.inf)
            rng = np.clip(rng, 0.0, rmax)
            pts.append(cam + d_e * rng[:, None])
        P = np.concatenate([np.atleast_2d(p) for p in pts])
        plat, plon, _ = earth.ecef_to_geodetic(P[:, 0], P[:, 1], P[:, 2], self.ellipsoid)
        x, y = self.geodetic_to_plane(plat, plon)
        ext = max(np.ptp(x), np.ptp(y))
        margin = self.config.mesh_spacing_m + ext**2 / (2.0 * 6.3e6) + 0.02 * ext
        return float(x.min() - margin), float(x.max() + margin), float(y.min() - margin), float(y.max() + margin)

    def tiles_for_view(self, cam_pos_e_m, C_ec, camera, max_range_m: float | None = None) -> list[tuple[int, int]]:
        """Indices of the tiles that may be visible from a camera pose (see :meth:`view_footprint_plane`)."""
        x0, x1, y0, y1 = self.view_footprint_plane(cam_pos_e_m, C_ec, camera, max_range_m)
        i0, j0 = self.tile_index(x0, y0)
        i1, j1 = self.tile_index(x1, y1)
        n = (int(i1) - int(i0) + 1) * (int(j1) - int(j0) + 1)
        if n > self.config.max_tiles:
            raise ValidationError("terrain.max_tiles", f">= {n} tiles for this view (or a lower camera range)",
                                  self.config.max_tiles)
        return [(i, j) for j in range(int(j0), int(j1) + 1) for i in range(int(i0), int(i1) + 1)]
