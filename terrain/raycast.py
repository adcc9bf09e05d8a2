"""Ground truth by ray casting the terrain meshes (open3d ``RaycastingScene``, the ``open3d-cpu`` build).

Pixel -> world point, visibility and occlusion of world points. The scene holds the
tiles a camera pose may see, in a local frame ``s``: ECEF axes translated to a float64
origin (the centre of the first tile), so open3d's float32 loses < 2 mm within 50 km
of it. The scene is rebuilt when a pose needs a tile it lacks, or is further than
``rebuild_distance_m`` from the origin.
"""

from __future__ import annotations

import numpy as np

from oins.errors import OinsError


def _o3d():
    try:
        import open3d as o3d
    except ImportError as exc:  # e.g. libusb missing on a bare Debian
        raise OinsError(f"open3d cannot be imported ({exc}); install open3d-cpu (and libusb-1.0-0)") from exc
    return o3d


class TerrainRaycaster:
    """Ray casting against the terrain tiles of a :class:`oins.terrain.tiles.TerrainModel`.

    Parameters
    ----------
    terrain : TerrainModel (shared with the renderer, so both see the same meshes)
    rebuild_distance_m : float
        The scene is re-centred when a camera is further than this from its origin.
    """

    def __init__(self, terrain, rebuild_distance_m: float = 30000.0):
        self.terrain = terrain
        self.rebuild_distance_m = rebuild_distance_m
        self._o3d = _o3d()
        self._scene = None
        self._keys: frozenset = frozenset()
        self._origin_e_m = np.zeros(3)
        self.scenes_built = 0

    # -- scene management ---------------------------------------------------------------------
    def _ensure(self, keys, cam_pos_e_m) -> None:
        keys = frozenset(keys)
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        if (self._scene is not None and keys <= self._keys
                and np.linalg.norm(cam - self._origin_e_m) < self.rebuild_distance_m):
            return
        o3d = self._o3d
        # exactly the needed tiles: adding the neighbours that happen to be cached made the scene
        # (and its float32 ranges, 0.7 mm) depend on what other stages or the frame cache had built,
        # so two runs of the same scenario and seed differed
        tiles = [self.terrain.tile(i, j, texture=False) for i, j in sorted(keys)]
        origin = tiles[0].origin_e_m.copy() if tiles else cam.copy()
        scene = o3d.t.geometry.RaycastingScene()
        for t in tiles:
            v_s = (t.origin_e_m - origin) + t.vertices_t_m @ t.C_et.T
            scene.add_triangles(o3d.core.Tensor(v_s.astype(np.float32)), o3d.core.Tensor(t.faces.astype(np.uint32)))
        self._scene = scene
        self._keys = keys
        self._origin_e_m = origin
        self.scenes_built += 1

    def prepare(self, cam_pos_e_m, C_ec, camera) -> None:
        """Make sure the scene holds every tile the camera pose may see."""
        self._ensure(self.terrain.tiles_for_view(cam_pos_e_m, C_ec, camera), cam_pos_e_m)

    def prepare_tiles(self, keys, cam_pos_e_m) -> None:
        """Put exactly these tile indices in the scene (for rays that are not camera pixels)."""
        self._ensure(keys, cam_pos_e_m)

    # -- casting -------------------------------------------------------------------------------
    def _cast_unit(self, origin_e_m, d_e) -> np.ndarray:
        """t_hit (N,) float32 for unit directions (N, 3) from one origin (3,) ECEF."""
        rays = np.empty((len(d_e), 6), dtype=np.float32)
        rays[:, :3] = np.asarray(origin_e_m, dtype=np.float64) - self._origin_e_m
        rays[:, 3:] = d_e
        return self._scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()

    def cast_rays(self, origins_e_m, dirs_e) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays against the current scene.

        Parameters
        ----------
        origins_e_m : (N, 3) or (3,) float64 ECEF ray origins, m
        dirs_e : (N, 3) ECEF directions (any length; normalised here)

        Returns
        -------
        range_m : (N,) float64 distance along the unit direction to the first hit (inf = miss)
        hit : (N,) bool
        """
        if self._scene is None:
            raise OinsError("TerrainRaycaster: call prepare() or cast() with a camera pose first")
        d = np.atleast_2d(np.asarray(dirs_e, dtype=np.float64))
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(np.asarray(origins_e_m, dtype=np.float64) - self._origin_e_m, d.shape)
        rays = np.concatenate([o, d], axis=1).astype(np.float32)
        ans = self._scene.cast_rays(self._o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(t)
        return t, hit

    def cast(self, cam_pos_e_m, C_ec, uv, camera) -> tuple[np.ndarray, np.ndarray]:
        """World points seen through pixels.

        Parameters
        ----------
        cam_pos_e_m : (3,) ECEF camera centre, m; C_ec : (3, 3) camera -> ECEF
        uv : (N, 2) pixel coordinates (OpenCV convention, see :mod:`oins.render.camera`)
        camera : PinholeCamera

        Returns
        -------
        points_e_m : (N, 3) float64 ECEF hit points (NaN where the ray misses), m
        hit : (N,) bool
        """
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        self.prepare(cam, C_ec, camera)
        d_e = camera.pixel_rays(uv) @ np.asarray(C_ec, dtype=np.float64).T
        d_e /= np.linalg.norm(d_e, axis=1, keepdims=True)
        t, hit = self.cast_rays(cam, d_e)
        pts = cam + d_e * np.where(hit, t, np.nan)[:, None]
        return pts, hit

    def mesh_height_m(self, lat_rad, lon_rad) -> np.ndarray:
        """Height of the terrain MESH (what is rendered) above the ellipsoid at geodetic points, m.

        Casts vertical rays down onto the tiles under the points (built if needed); NaN where
        no tile is hit. The analytic model height is ``TerrainModel.height_at``; the two
        differ by the linear interpolation between vertices.
        """
        from oins import earth

        lat = np.atleast_1d(np.asarray(lat_rad, dtype=np.float64))
        lon = np.atleast_1d(np.asarray(lon_rad, dtype=np.float64))
        t = self.terrain
        x, y = t.geodetic_to_plane(lat, lon)
        ix, iy = t.tile_index(x, y)
        # the tiles under the points and their neighbours (points on tile edges)
        keys = {(i + di, j + dj) for i, j in zip(ix.tolist(), iy.tolist()) for di in (-1, 0, 1) for dj in (-1, 0, 1)}
        top = t.height_range_m[1] + 1000.0
        start = np.stack(earth.geodetic_to_ecef(lat, lon, top, t.ellipsoid), axis=1)
        up = earth.C_en(lat, lon)[..., :, 2].reshape(-1, 3)
        self._ensure(keys, start.mean(axis=0))
        rays = np.concatenate([start - self._origin_e_m, -up], axis=1).astype(np.float32)
        th = self._scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        pts = start - up * th[:, None]
        _, _, h = earth.ecef_to_geodetic(pts[:, 0], pts[:, 1], pts[:, 2], t.ellipsoid)
        return np.where(np.isfinite(th), h, np.nan)

    def depth_image(self, cam_pos_e_m, C_ec, camera) -> np.ndarray:
        """(H, W) float32 z_c depth of every pixel centre by ray casting (0 = no terrain), m."""
        W, H = camera.width_px, camera.height_px
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        self.prepare(cam, C_ec, camera)
        rays_c = camera.pixel_rays(uv)
        inv_norm = 1.0 / np.linalg.norm(rays_c, axis=1)
        d_e = (rays_c * inv_norm[:, None]) @ np.asarray(C_ec, dtype=np.float64).T
        t = self._cast_unit(cam, d_e)
        z = np.where(np.isfinite(t), t * inv_norm, 0.0)  # rays_c has z = 1: z_c = range / |ray|
        return z.reshape(H, W).astype(np.float32)

    def visible(self, points_e_m, cam_pos_e_m, C_ec, camera, tol_m: float | None = None,
                margin_px: float = 0.0) -> np.ndarray:
        """(N,) bool: world points inside the image and not hidden by terrain.

        A point is visible when it projects inside the image (shrunk by ``margin_px``), lies
        in front of the camera, and the ray from the camera towards it first hits the terrain
        no nearer than ``range - tol`` (default ``tol = 0.5 m + 1e-4 range``; points on the
        surface itself count as visible).
        """
        from oins.render.pose import world_to_pixel

        p = np.atleast_2d(np.asarray(points_e_m, dtype=np.float64))
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        uv, depth = world_to_pixel(p, cam, C_ec, camera)
        inside = (depth > 0) & camera.in_image(np.nan_to_num(uv, nan=-1e9), margin_px)
        out = np.zeros(len(p), dtype=bool)
        if not inside.any():
            return out
        self.prepare(cam, C_ec, camera)
        d = p[inside] - cam
        rng = np.linalg.norm(d, axis=1)
        t, hit = self.cast_rays(cam, d)
        tol = 0.5 + 1e-4 * rng if tol_m is None else tol_m
        out[inside] = ~hit | (t >= rng - tol)
        return out

    def occluded(self, points_e_m, cam_pos_e_m, tol_m: float | None = None) -> np.ndarray:
        """(N,) bool: terrain lies between the camera and each point (uses the current scene)."""
        p = np.atleast_2d(np.asarray(points_e_m, dtype=np.float64))
        d = p - np.asarray(cam_pos_e_m, dtype=np.float64)
        rng = np.linalg.norm(d, axis=1)
        t, hit = self.cast_rays(cam_pos_e_m, d)
        tol = 0.5 + 1e-4 * rng if tol_m is None else tol_m
        return hit & (t < rng - tol)
