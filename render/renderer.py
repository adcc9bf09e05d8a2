"""Off-screen rendering of the terrain tiles (pyrender on OSMesa), colour and depth.

Precision: the GL "world" is the camera frame itself. Each tile's model matrix is
``T_gl,t = [G C_ec^T C_et | G C_ec^T (o_t - cam)]`` computed in float64 (``G = diag(1, -1, -1)``
turns OpenCV camera axes into OpenGL's), so float32 in the GPU pipeline only ever sees
tile-local vertices (< 3 km) and camera-relative offsets (< 30 km): sub-millimetre.
Projection: ``pyrender.IntrinsicsCamera(fx, fy, cx + 0.5, cy + 0.5)`` reproduces the
OpenCV pixel convention of :class:`oins.render.camera.PinholeCamera` exactly (GL pixel
centres sit at half-integers). Depth is pyrender's linearised depth buffer: z_c, m, 0
where no terrain is hit.
Shading: flat (unlit, ``RenderFlags.FLAT``), ``metallicFactor = 0``, the texture mip-mapped with a
level-of-detail bias of -0.5 (:data:`TEXTURE_LOD_BIAS`: a minified texture is averaged over about
the pixel's own footprint, as a square pixel does, not over twice it). With ``[light] model =
"sun"`` (default) the texture uploaded is the bare albedo times the light map of the frame's sun
time (:mod:`oins.render.lighting`: shading from the normals, cast shadows, sky light, per
texel), a new upload per tile and ``sun_step_s``; with
``"baked"`` the texture's fixed hill-shade is all. After the frame cache: aerial perspective
(:mod:`oins.render.atmosphere`), motion blur and rolling shutter (:mod:`oins.render.motion`),
vignetting, exposure and noise in electrons (:mod:`oins.render.sensor`), then the legacy
``[camera]`` effects (:mod:`oins.render.effects`).
Distortion: a distorted camera is rendered as a pinhole image on a canvas that covers
the distorted field of view, then resampled (colour bilinear, depth nearest).
"""

from __future__ import annotations

import functools
import logging
import os
import weakref
import zipfile
import zlib
from dataclasses import dataclass

import numpy as np

from oins.errors import InputError, OinsError
from oins.render.cache import (DEPTH_MEMBER, RENDER_VERSION, RGB_MEMBER, FrameCache, code_digest, digest_json, file_digest,
                               pose_key)
from oins.render.camera import PinholeCamera
from oins.render.effects import apply_effects
from oins.render.pose import camera_pose

log = logging.getLogger(__name__)

#: Largest canvas side tried at all, px (OpenGL 4.5's minimum GL_MAX_RENDERBUFFER_SIZE; the
#: context's own, possibly smaller, limit is checked once it exists).
GL_SIZE_CEILING_PX = 16384
#: OpenCV camera axes -> OpenGL camera axes (x right, y up, z backwards).
G_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass
class Frame:
    """One rendered frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8 (image effects applied)
    depth_m : (H, W) float32, z_c depth along the optical axis, m (0 where no terrain); None when
        the frame was rendered with ``depth=False``
    cam_pos_e_m : (3,) float64 ECEF camera centre, m (TRUE pose)
    C_ec : (3, 3) float64 camera -> ECEF (TRUE attitude, true boresight)
    K : (3, 3) float64 intrinsics of the TRUE camera
    dist_coeffs : (5,) float64 of the TRUE camera
    t_s : float or None, scenario time of the frame
    exposure_s : float or None, the sensor's exposure time (None without the sensor model)
    sun_az_el_rad : (azimuth from true north, elevation) of the sun of the frame, rad, or None
        (``[light] model = "baked"``)
    """

    rgb: np.ndarray
    depth_m: np.ndarray | None
    cam_pos_e_m: np.ndarray
    C_ec: np.ndarray
    K: np.ndarray
    dist_coeffs: np.ndarray
    t_s: float | None = None
    exposure_s: float | None = None
    sun_az_el_rad: tuple[float, float] | None = None


def _delete_gl(gl) -> None:
    try:
        gl.delete()
    except Exception:  # noqa: BLE001 - best effort at shutdown
        pass


def _import_pyrender(backend: str = "osmesa"):
    current = os.environ.get("PYOPENGL_PLATFORM")
    if current is None:
        os.environ["PYOPENGL_PLATFORM"] = backend
    elif current != backend:
        log.warning("PYOPENGL_PLATFORM is %r; backend %r requested (OpenGL's platform is fixed per process)",
                    current, backend)
    import pyrender

    return pyrender


def gl_max_size_px(offscreen) -> int | None:
    """The largest framebuffer side, px, the context of a pyrender ``OffscreenRenderer`` can
    draw (min of ``GL_MAX_VIEWPORT_DIMS`` and ``GL_MAX_RENDERBUFFER_SIZE``; None if unknown)."""
    try:
        from OpenGL.GL import GL_MAX_RENDERBUFFER_SIZE, GL_MAX_VIEWPORT_DIMS, glGetIntegerv

        offscreen._platform.make_current()
        dims = np.atleast_1d(glGetIntegerv(GL_MAX_VIEWPORT_DIMS))
        rb = int(np.atleast_1d(glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE))[0])
        return int(min(int(dims.min()), rb))
    except Exception:  # noqa: BLE001 - a platform without the query: the schema's limit stays the only one
        return None


#: Level-of-detail bias of the tile textures' mip-map filter, in octaves. OpenGL picks the mip level
#: whose texels are as large as the pixel's footprint, filters it bilinearly (a tent two of those
#: texels wide) and blends in the next, twice coarser level: a pixel then averages a minified texture
#: over about twice its own footprint (white-noise texels of half a pixel lost 0.16 dex more power at
#: 0.2..0.35 cycles/px than square pixels integrating them do, tests/render/test_texture_filter.py;
#: the demo's frames over a 3.4 m texture at 6.8 m pixels: land slope -2.68, against -2.55 for its
#: 6.8 m texture). -0.5 matches the square pixel (0.02 dex in that test; -0.75 is 0.05 dex sharper,
#: -1 0.1 dex); the demo over the 3.4 m texture then measures -2.52. A texture magnified (texels at
#: least a pixel, the automatic texel of :func:`oins.terrain.tiles.auto_texel_m`) is read as before,
#: save where its pixels are larger than the texels (the frame's edges, a bank): no trilinear blend there.
TEXTURE_LOD_BIAS = -0.5


@functools.cache
def _biased_texture(pyrender):
    """A subclass of ``pyrender.Texture`` whose OpenGL texture has ``GL_TEXTURE_LOD_BIAS`` =
    :data:`TEXTURE_LOD_BIAS` (pyrender's sampler has no such field)."""

    class BiasedTexture(pyrender.Texture):
        def _add_to_context(self):
            from OpenGL.GL import GL_TEXTURE_LOD_BIAS, glBindTexture, glTexParameterf

            super()._add_to_context()
            glBindTexture(self.tex_type, self._texid)
            glTexParameterf(self.tex_type, GL_TEXTURE_LOD_BIAS, TEXTURE_LOD_BIAS)
            glBindTexture(self.tex_type, 0)

    return BiasedTexture


def tile_texture(pyrender, source: np.ndarray):
    """A pyrender Texture of a tile's (n, n, 3) uint8 colour image (mip-mapped with the level-of-detail
    bias :data:`TEXTURE_LOD_BIAS`, clamped at the edges)."""
    from pyrender.constants import GLTF

    return _biased_texture(pyrender)(
        source=source, source_channels="RGB",
        sampler=pyrender.Sampler(magFilter=GLTF.LINEAR, minFilter=GLTF.LINEAR_MIPMAP_LINEAR,
                                 wrapS=GLTF.CLAMP_TO_EDGE, wrapT=GLTF.CLAMP_TO_EDGE))


def tile_mesh(pyrender, tile, light_map: np.ndarray | None = None):
    """A pyrender Mesh of a tile (float32 positions in the tile frame, flat textured material).

    ``light_map`` (n, n) multiplies the albedo texture per texel (see :mod:`oins.render.lighting`):
    the texture uploaded is the lit one at full 8-bit range, its gain the vertex colour.
    """
    from pyrender.constants import GLTF

    from oins.render.lighting import lit_texture

    color = None
    if light_map is None:
        source = tile.texture
    else:
        source, gain = lit_texture(tile.texture, light_map)
        color = np.full((len(tile.vertices_t_m), 4), gain, np.float32)
        color[:, 3] = 1.0
    mat = pyrender.MetallicRoughnessMaterial(baseColorTexture=tile_texture(pyrender, source),
                                             metallicFactor=0.0, roughnessFactor=1.0,
                                             baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=False)
    prim = pyrender.Primitive(positions=tile.vertices_t_m.astype(np.float32), indices=tile.faces,
                              texcoord_0=tile.uv, material=mat, mode=GLTF.TRIANGLES, color_0=color)
    return pyrender.Mesh([prim])


class TileRenderer:
    """Renders a set of terrain tiles from a camera pose (the low-level part of :class:`ScenarioRenderer`).

    Parameters
    ----------
    camera : PinholeCamera
    znear_m, zfar_m : clipping distances, m
    max_gl_tiles : how many tiles stay uploaded to OpenGL (least recently used are dropped)
    backend : "osmesa" (default) or "egl"
    """

    def __init__(self, camera: PinholeCamera, znear_m: float = 100.0, zfar_m: float = 200000.0,
                 max_gl_tiles: int = 64, backend: str = "osmesa"):
        self.pyrender = _import_pyrender(backend)
        pr = self.pyrender
        self.camera = camera
        self.znear_m = znear_m
        self.zfar_m = zfar_m
        self.max_gl_tiles = max_gl_tiles
        self._canvas = self._canvas_geometry(camera)
        cw, ch, K_r = self._canvas
        self.render_K = K_r
        self.scene = pr.Scene(bg_color=[0.0, 0.0, 0.0, 1.0], ambient_light=[1.0, 1.0, 1.0])
        cam = pr.IntrinsicsCamera(fx=K_r[0, 0], fy=K_r[1, 1], cx=K_r[0, 2] + 0.5, cy=K_r[1, 2] + 0.5,
                                  znear=znear_m, zfar=zfar_m)
        self.scene.add(cam, pose=np.eye(4))
        if max(cw, ch) > GL_SIZE_CEILING_PX:  # refuse before allocating such a framebuffer
            from oins.errors import InputError

            raise InputError(f"[camera] width_px x height_px = {camera.width_px} x {camera.height_px} needs a "
                             f"{cw} x {ch} canvas (distortion widens it), above {GL_SIZE_CEILING_PX} px: "
                             "use a smaller image or less distortion")
        try:
            self.gl = pr.OffscreenRenderer(cw, ch)
        except Exception as exc:  # the GL platform failing is an environment problem, say so plainly
            raise OinsError(f"cannot create an off-screen OpenGL context ({backend}): {exc}; "
                            "install libosmesa6 and set PYOPENGL_PLATFORM=osmesa") from exc
        # delete the GL context before interpreter shutdown (pyrender's __del__ would run too late)
        self._finalizer = weakref.finalize(self, _delete_gl, self.gl)
        limit = gl_max_size_px(self.gl)
        if limit is not None and max(cw, ch) > limit:
            self.close()
            from oins.errors import InputError

            raise InputError(f"[camera] width_px x height_px = {camera.width_px} x {camera.height_px} needs a "
                             f"{cw} x {ch} canvas, above this OpenGL's limit of {limit} px ({backend}): "
                             "use a smaller image")
        self._nodes: dict = {}  # tile index -> node, in least-recently-used order
        self._remap = self._distortion_maps() if camera.distorted else None
        self.flags = pr.RenderFlags.FLAT

    def gl_info(self) -> list[str]:
        """OpenGL vendor, renderer and version strings of the context (part of the frame-cache key)."""
        if getattr(self, "_gl_info", None) is None:
            try:
                from OpenGL.GL import GL_RENDERER, GL_VENDOR, GL_VERSION, glGetString

                self.gl._platform.make_current()
                info = [glGetString(x) for x in (GL_VENDOR, GL_RENDERER, GL_VERSION)]
                self._gl_info = [x.decode("ascii", "replace") if isinstance(x, bytes) else str(x) for x in info]
            except Exception as exc:  # noqa: BLE001 - a platform without the query still renders
                self._gl_info = [f"unknown ({type(exc).__name__})"]
            import OpenGL

            self._gl_info += [f"pyrender {getattr(self.pyrender, '__version__', '?')}", f"PyOpenGL {OpenGL.__version__}"]
        return self._gl_info

    # -- canvas for distorted cameras ----------------------------------------------------------
    @staticmethod
    def _canvas_geometry(camera: PinholeCamera):
        W, H = camera.width_px, camera.height_px
        K = camera.K.copy()
        if not camera.distorted:
            return W, H, K
        u = np.concatenate([np.linspace(-0.5, W - 0.5, 64), np.full(64, W - 0.5), np.linspace(-0.5, W - 0.5, 64),
                            np.full(64, -0.5)])
        v = np.concatenate([np.full(64, -0.5), np.linspace(-0.5, H - 0.5, 64), np.full(64, H - 0.5),
                            np.linspace(-0.5, H - 0.5, 64)])
        rays = camera.pixel_rays(np.stack([u, v], 1))
        us = K[0, 0] * rays[:, 0] + K[0, 2]
        vs = K[1, 1] * rays[:, 1] + K[1, 2]
        left = int(np.ceil(max(0.0, -0.5 - us.min()))) + 2
        right = int(np.ceil(max(0.0, us.max() - (W - 0.5)))) + 2
        top = int(np.ceil(max(0.0, -0.5 - vs.min()))) + 2
        bottom = int(np.ceil(max(0.0, vs.max() - (H - 0.5)))) + 2
        K[0, 2] += left
        K[1, 2] += top
        return W + left + right, H + top + bottom, K

    def _distortion_maps(self):
        cam = self.camera
        W, H = cam.width_px, cam.height_px
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        rays = cam.pixel_rays(np.stack([uu.ravel(), vv.ravel()], 1))
        K = self.render_K
        mapx = (K[0, 0] * rays[:, 0] + K[0, 2]).reshape(H, W).astype(np.float32)
        mapy = (K[1, 1] * rays[:, 1] + K[1, 2]).reshape(H, W).astype(np.float32)
        return mapx, mapy

    # -- tiles ------------------------------------------------------------------------------------
    def _node_for(self, tile, light=None):
        """The scene node of a tile; ``light`` = (stamp, (n, n) light map) or None (unlit albedo)."""
        entry = self._nodes.pop(tile.index, None)
        stamp = None if light is None else light[0]
        node = None if entry is None else entry[0]
        stale = (node is None or node.mesh is None or entry[1] != stamp
                 or node.mesh.primitives[0].positions.shape[0] != len(tile.vertices_t_m))
        if stale:  # a new light: a new texture (the old one leaves the GL context with its mesh)
            if node is not None:
                self.scene.remove_node(node)
            node = self.scene.add(tile_mesh(self.pyrender, tile, None if light is None else light[1]))
        self._nodes[tile.index] = (node, stamp)  # most recently used last
        return node

    def _evict(self):
        while len(self._nodes) > self.max_gl_tiles:
            key = next(iter(self._nodes))
            self.scene.remove_node(self._nodes.pop(key)[0])

    @property
    def gl_tile_count(self) -> int:
        return len(self._nodes)

    def tile_visible(self, tile, R_ct: np.ndarray, t_c: np.ndarray) -> bool:
        """Conservative frustum test of a tile's bounding box (camera-frame rotation/offset of the tile)."""
        lo, hi = tile.bbox_t_m
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        pc = corners @ R_ct.T + t_c
        K = self.render_K
        cw, ch, _ = self._canvas
        tl = (K[0, 2] + 0.5) / K[0, 0] * 1.05 + 1e-3
        tr = (cw - 0.5 - K[0, 2]) / K[0, 0] * 1.05 + 1e-3
        tt = (K[1, 2] + 0.5) / K[1, 1] * 1.05 + 1e-3
        tb = (ch - 0.5 - K[1, 2]) / K[1, 1] * 1.05 + 1e-3
        x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
        if np.all(z < self.znear_m) or np.all(z > self.zfar_m):
            return False
        if np.all(x > tr * z) or np.all(-x > tl * z) or np.all(y > tb * z) or np.all(-y > tt * z):
            return False
        return True

    def render(self, tiles, cam_pos_e_m, C_ec, light=None) -> tuple[np.ndarray, np.ndarray]:
        """Render ``tiles`` (list of :class:`oins.terrain.tiles.Tile`) from a camera pose.

        ``light``: None (unlit, the texture as it is) or a function ``tile -> (stamp, (n, n) light
        map)`` (the stamp says when the light map changed).
        Returns ``rgb`` (H, W, 3) uint8 and ``depth_m`` (H, W) float32 (z_c, 0 = no terrain).
        """
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        C_ce = np.asarray(C_ec, dtype=np.float64).T
        wanted = set()
        for tile in tiles:
            R_ct = C_ce @ tile.C_et
            t_c = C_ce @ (tile.origin_e_m - cam)
            if not self.tile_visible(tile, R_ct, t_c):
                continue
            node = self._node_for(tile, None if light is None else light(tile))
            pose = np.eye(4)
            pose[:3, :3] = G_CV_TO_GL @ R_ct
            pose[:3, 3] = G_CV_TO_GL @ t_c
            self.scene.set_pose(node, pose)
            wanted.add(tile.index)
        for key, (node, _) in self._nodes.items():
            node.mesh.is_visible = key in wanted
        self._evict()
        rgb, depth = self.gl.render(self.scene, flags=self.flags)
        if self._remap is not None:
            import cv2

            mapx, mapy = self._remap
            rgb = cv2.remap(np.ascontiguousarray(rgb), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            depth = cv2.remap(np.ascontiguousarray(depth), mapx, mapy, cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_CONSTANT)
        return np.ascontiguousarray(rgb), np.ascontiguousarray(depth, dtype=np.float32)

    def close(self):
        """Release the OpenGL context (also done automatically at exit)."""
        if getattr(self, "gl", None) is not None:
            self._finalizer()
            self.gl = None


def nadir_gsd_m(camera: PinholeCamera, scenario) -> float:
    """Ground sample distance, m, of the camera looking straight down from the lowest waypoint
    height above the middle of the ground's height range (a DEM's real range, see
    :func:`oins.terrain.tiles.ground_height_range_m`; ``K[0, 0]`` pixels per radian)."""
    from oins.terrain.config import TerrainConfig
    from oins.terrain.tiles import ground_height_range_m

    cfg = getattr(scenario, "terrain", None) or TerrainConfig()
    lo, hi = ground_height_range_m(cfg)
    h = min(w.h_m for w in scenario.route.waypoints) - 0.5 * (lo + hi)
    return max(h, 1.0) / camera.K[0, 0]


class ScenarioRenderer:
    """Renders a scenario's camera frames: terrain model + true camera + renderer + frame cache + effects.

    Parameters
    ----------
    scenario : oins.scenarios.schema.Scenario (its ``terrain``, ``camera``, ``seed``, ``route`` are used;
        absent sections take their defaults)
    seed : int, optional
        Run seed (default: the scenario's). It draws the image noise only: the terrain's seed is
        ``[terrain] seed``, else the scenario file's ``seed`` key (never a ``--seed`` override),
        so runs with other seeds see the same ground and share cached frames.
    camera : PinholeCamera, optional
        The TRUE camera, which renders (default: :meth:`PinholeCamera.true_from_config` of ``[camera]``).
    nominal_camera : PinholeCamera, optional
        The camera the estimator assumes (default: :meth:`PinholeCamera.from_config` of ``[camera]``,
        or ``camera`` itself when that is given).
    terrain : oins.terrain.tiles.TerrainModel, optional (default: from ``[terrain]``)
    effects : bool
        Apply the ``[camera]`` image effects (noise, blur, JPEG) after the cache. Noise is drawn
        from a generator seeded by the run seed and the camera pose, so frames are reproducible.
    frame_cache : oins.render.cache.FrameCache or a folder, optional
        Disk cache of clean renders (:mod:`oins.render.cache`); None = render every frame.

    Attributes
    ----------
    camera, true_camera : the true camera (``Frame.K`` and ``Frame.dist_coeffs`` are its values);
        truth scoring (ray casts, projections of true points) uses it
    nominal_camera : what the estimator (front-end prediction, filter) must use instead
    """

    def __init__(self, scenario, seed: int | None = None, camera: PinholeCamera | None = None, terrain=None,
                 effects: bool = True, frame_cache=None, nominal_camera: PinholeCamera | None = None):
        from oins.render.config import CameraConfig, LightConfig
        from oins.terrain.tiles import TerrainModel

        self.scenario = scenario
        self.light_config = getattr(scenario, "light", None) or LightConfig()
        self.seed = scenario.seed if seed is None else int(seed)
        self.camera_config = getattr(scenario, "camera", None) or CameraConfig()
        if camera is not None:
            self.camera = camera
            self.nominal_camera = nominal_camera if nominal_camera is not None else camera
        else:
            self.camera = PinholeCamera.true_from_config(self.camera_config)
            self.nominal_camera = (nominal_camera if nominal_camera is not None
                                   else PinholeCamera.from_config(self.camera_config))
        # the texel size follows the nominal camera: a calibration error never changes the ground
        self.terrain = terrain if terrain is not None else TerrainModel.from_scenario(
            scenario, camera_gsd_m=nadir_gsd_m(self.nominal_camera, scenario))
        baked = self.light_config.model == "baked"
        if self.terrain.baked_hillshade != baked:  # the texture must not carry a second, fixed sun
            self.terrain.baked_hillshade = baked
            for t in self.terrain._tiles.values():
                t.texture = t.classes = None
        self._lights: dict = {}  # (tile index, sun time) -> TileLight, least recently used first
        self._rays_c: np.ndarray | None = None
        self._vignetting: np.ndarray | None = None
        self._warned_night = False
        self._check_daylight()
        self.effects = effects
        cc = self.camera_config
        self.tiles = TileRenderer(self.camera, cc.znear_m, cc.zfar_m, max_gl_tiles=self.terrain.config.max_tiles,
                                  backend=cc.backend)
        if frame_cache is not None and not isinstance(frame_cache, FrameCache):
            frame_cache = FrameCache(frame_cache)
        self.frame_cache: FrameCache | None = frame_cache
        #: True: a frame the cache lacks is an error, never rendered (``oins replay --frontend rerun``)
        self.cache_only = False
        self._static_digest: str | None = None

    def clone(self) -> "ScenarioRenderer":
        """A renderer of the same frames with an OpenGL context of its own (for another thread):
        same scenario, seed, cameras, effects and frame cache; the terrain (and its tiles) shared."""
        twin = ScenarioRenderer(self.scenario, seed=self.seed, camera=self.camera, terrain=self.terrain,
                                effects=self.effects, frame_cache=self.frame_cache,
                                nominal_camera=self.nominal_camera)
        twin.cache_only = self.cache_only
        return twin

    @property
    def true_camera(self) -> PinholeCamera:
        return self.camera

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def visible_tiles(self, cam_pos_e_m, C_ec):
        """The (built, cached) tiles that a camera pose may see."""
        return [self.terrain.tile(i, j) for i, j in self.terrain.tiles_for_view(cam_pos_e_m, C_ec, self.camera)]

    # -- cache key ----------------------------------------------------------------------------
    def key_material(self) -> dict:
        """Everything but the pose that determines a clean frame (see :mod:`oins.render.cache`)."""
        t = self.terrain
        cfg = t.config.model_dump(mode="json")
        cfg.pop("max_tiles", None)
        cfg["seed"] = t.seed
        files = {}
        for name in ("dem_path", "orthophoto_path"):
            if cfg.get(name):
                files[name] = file_digest(cfg[name])
        cam = self.camera
        cc = self.camera_config
        return {
            "render_version": RENDER_VERSION,
            "code": code_digest(),
            "gl": self.tiles.gl_info(),
            "terrain": {"config": cfg, "files": files, "texel_m": t.texel_m,
                        "origin_rad": [t.origin_lat_rad.hex(), t.origin_lon_rad.hex()],
                        "ellipsoid": [t.ellipsoid.a_m.hex(), t.ellipsoid.f.hex()]},
            "camera": {"size_px": [cam.width_px, cam.height_px], "K": [float(x).hex() for x in cam.K.ravel()],
                       "dist": [float(x).hex() for x in cam.dist_coeffs]},
            "render": {"znear_m": float(cc.znear_m).hex(), "zfar_m": float(cc.zfar_m).hex(), "backend": cc.backend,
                       "flags": int(self.tiles.flags)},
            "light": self.light_config.model_dump(mode="json"),
        }

    def frame_key(self, cam_pos_e_m, C_ec, t_s: float | None = None) -> str:
        """Cache key (hex SHA-256) of the clean frame seen from a pose at scenario time ``t_s``
        (the sun's time grid point, :meth:`sun_time_utc`, is part of it with the sun model)."""
        if self._static_digest is None:
            self._static_digest = digest_json(self.key_material())
        static = self._static_digest
        if self.lit:
            static = f"{static}|sun {self.sun_time_utc(t_s).isoformat()}"
        return pose_key(static, cam_pos_e_m, C_ec)

    # -- light --------------------------------------------------------------------------------
    @property
    def lit(self) -> bool:
        """True when the renderer lights the ground with the sun (``[light] model = "sun"``)."""
        return self.light_config.model == "sun"

    def sun_time_utc(self, t_s: float | None):
        """The UTC instant whose sun lights the frame at scenario time ``t_s`` (None: the start):
        the start time plus ``t_s``, floored to ``[light] sun_step_s``."""
        import datetime as dt
        import math

        start = self.scenario.route.start_time_utc
        step = self.light_config.sun_step_s
        epoch = start.timestamp() + (0.0 if t_s is None else float(t_s))
        return dt.datetime.fromtimestamp(math.floor(epoch / step) * step, tz=dt.timezone.utc)

    def _check_daylight(self) -> None:
        from oins.render.sun import sun_az_el_rad

        if not self.lit:
            return
        w = self.scenario.route.waypoints[0]
        import math

        when = self.scenario.route.start_time_utc
        _, el = sun_az_el_rad(math.radians(w.lat_deg), math.radians(w.lon_deg), when)
        if el <= 0.0:
            self._warned_night = True
            log.warning("the sun is %.1f deg below the horizon at the route's start (%s at %.3f, %.3f deg): "
                        "the frames are night frames (sky light only); set [route] start_time_utc for daylight",
                        -math.degrees(el), when.isoformat(), w.lat_deg, w.lon_deg)

    def tile_light(self, tile, t_s: float | None):
        """(stamp, (n, n) light map of its texels) of a tile at scenario time ``t_s`` (cached per sun time)."""
        from oins.render.lighting import tile_light

        when = self.sun_time_utc(t_s)
        key = (tile.index, when)
        got = self._lights.pop(key, None)
        if got is None:
            got = tile_light(self.terrain, tile, when, self.light_config)
        self._lights[key] = got
        while len(self._lights) > 2 * self.terrain.config.max_tiles:
            self._lights.pop(next(iter(self._lights)))
        return when, got.light_map

    def frame_sun(self, cam_pos_e_m, t_s: float | None):
        """``(az, el, E_h)`` of the frame: the sun (rad) seen below the camera at :meth:`sun_time_utc`,
        and the flat-ground irradiance it gives (relative, :mod:`oins.render.sun`)."""
        import math

        from oins import earth
        from oins.render.sun import clear_sky_irradiance, sun_az_el_rad

        lat, lon, _ = earth.ecef_to_geodetic(*np.asarray(cam_pos_e_m, float), ellipsoid=self.terrain.ellipsoid)
        az, el = sun_az_el_rad(float(lat), float(lon), self.sun_time_utc(t_s))
        E_b, E_d = clear_sky_irradiance(el, self.light_config.turbidity)
        return az, el, E_b * max(math.sin(el), 0.0) + E_d

    # -- rendering ------------------------------------------------------------------------------
    def render_clean(self, cam_pos_e_m, C_ec, depth: bool = True,
                     t_s: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The clean (effect-free) render of a pose at scenario time ``t_s`` (the sun's: None = the
        start) through the frame cache: ``rgb`` (H, W, 3) uint8 and ``depth_m`` (H, W) float32
        (None unless ``depth``)."""
        cam = np.asarray(cam_pos_e_m, dtype=np.float64)
        C = np.asarray(C_ec, dtype=np.float64)
        key = None
        if self.frame_cache is not None:
            key = self.frame_key(cam, C, t_s)
            got = self.frame_cache.get(key, (self.camera.height_px, self.camera.width_px), depth)
            if got is not None:
                return got
        if self.cache_only:
            where = self.frame_cache.root if self.frame_cache is not None else "no frame cache"
            raise InputError(f"{where}: the frame of t = {t_s} s is not cached (cache-only renderer)")
        light = (lambda tile: self.tile_light(tile, t_s)) if self.lit else None
        rgb, dep = self.tiles.render(self.visible_tiles(cam, C), cam, C, light=light)
        if key is not None:
            self.frame_cache.put(key, rgb, dep if depth else None)
        return rgb, (dep if depth else None)

    def pixel_rays_c(self) -> np.ndarray:
        """(H, W, 3) camera-frame rays (z = 1) of the true camera's pixels (computed once)."""
        if self._rays_c is None:
            cam = self.camera
            uu, vv = np.meshgrid(np.arange(cam.width_px, dtype=np.float64), np.arange(cam.height_px, dtype=np.float64))
            self._rays_c = cam.pixel_rays(np.stack([uu.ravel(), vv.ravel()], 1)).reshape(cam.height_px, cam.width_px, 3)
        return self._rays_c

    @property
    def _post(self) -> bool:
        """True when the frame goes through the air / sensor chain after the cache."""
        cc = self.camera_config
        return ((self.lit and self.light_config.haze) or cc.sensor != "off" or cc.vignetting > 0
                or cc.rolling_shutter_s > 0)

    @property
    def _post_needs_depth(self) -> bool:
        """True when that chain needs the depth (haze: the range; motion: the ground points)."""
        cc = self.camera_config
        return ((self.lit and self.light_config.haze) or (cc.sensor != "off" and cc.motion_blur)
                or cc.rolling_shutter_s > 0)

    def _sensor_chain(self, rgb, dep, cam, C, t_s, rng, pose_at):
        """Aerial perspective, motion, vignetting, exposure and noise of a clean frame (see the module
        docstring); returns ``(rgb uint8, exposure_s or None, (az, el))``."""
        import math

        from oins import earth
        from oins.render import atmosphere, motion, sensor
        from oins.render.lighting import RENDER_HEADROOM

        cc = self.camera_config
        lc = self.light_config
        az, el, E_h = self.frame_sun(cam, t_s)
        if el <= 0.0 and not self._warned_night:
            self._warned_night = True
            log.warning("the sun is below the horizon at t = %s s (%s): night frames", t_s,
                        self.sun_time_utc(t_s).isoformat())
        E_ref = E_h if E_h > 0 else 1e-3  # the sky of twilight, roughly
        scale = E_ref / (RENDER_HEADROOM if self.lit else 1.0)
        L = rgb.astype(np.float32) * np.float32(scale / 255.0)
        rays = self.pixel_rays_c()
        if self.lit and lc.haze and dep is not None:
            lat, lon, h = earth.ecef_to_geodetic(*cam, ellipsoid=self.terrain.ellipsoid)
            up_c = C.T @ earth.C_en(float(lat), float(lon))[:, 2]
            L = atmosphere.apply_haze(L, dep, rays, up_c, float(h), E_ref, lc.visibility_km * 1000.0)
        if self._vignetting is None and cc.vignetting > 0:
            self._vignetting = sensor.vignetting_map(rays, cc.vignetting)
        vig = self._vignetting
        if cc.sensor == "off":
            T = None
        else:
            T = sensor.exposure_time_s(L if vig is None else L * vig[..., None], cc)
        if pose_at is not None and t_s is not None and dep is not None:
            if cc.motion_blur and T is not None:
                p0, C0 = pose_at(t_s - 0.5 * T)
                p1, C1 = pose_at(t_s + 0.5 * T)
                L = motion.motion_blur(L, motion.image_motion_px(dep, rays, self.camera, p0, C0, p1, C1))
            if cc.rolling_shutter_s > 0:
                p0, C0 = pose_at(t_s - 0.5 * cc.rolling_shutter_s)
                p1, C1 = pose_at(t_s + 0.5 * cc.rolling_shutter_s)
                L = motion.rolling_shutter(L, motion.image_motion_px(dep, rays, self.camera, p0, C0, p1, C1))
        if vig is not None:
            L = L * vig[..., None]
        if T is None:
            out = np.clip(np.rint(L * np.float32(255.0 / scale)), 0, 255).astype(np.uint8)
            if cc.color == "mono":
                out = np.repeat(np.clip(np.rint(out.astype(np.float32) @ sensor.LUMA_601), 0, 255)
                                .astype(np.uint8)[..., None], 3, axis=2)
        else:
            out = sensor.expose(L, T, cc, rng)
        return out, T, ((az, el) if self.lit else None)

    def render(self, cam_pos_e_m, C_ec, t_s: float | None = None, depth: bool = True, pose_at=None) -> Frame:
        """Render the frame seen from ``cam_pos_e_m`` (3,) ECEF m with attitude ``C_ec`` (3, 3) at
        scenario time ``t_s`` (s; None = the route's start, for the sun).

        The clean image comes from the cache when it holds it; the air, the motion and the sensor
        are applied afterwards (``pose_at(t) -> (pos, C_ec)`` gives the camera's motion for the
        blur and the rolling shutter; without it the camera is still). ``depth=False`` leaves
        ``Frame.depth_m`` None.
        """
        cam = np.asarray(cam_pos_e_m, dtype=np.float64).copy()
        C = np.asarray(C_ec, dtype=np.float64).copy()
        post = self.effects and self._post
        rgb, dep = self.render_clean(cam, C, depth=depth or (post and self._post_needs_depth), t_s=t_s)
        cc = self.camera_config
        T = None
        sun = None
        if self.effects:
            rng = np.random.default_rng([self.seed, zlib.crc32(b"camera-noise"),
                                         zlib.crc32(cam.tobytes() + C.tobytes())])
            if post:
                rgb, T, sun = self._sensor_chain(rgb, dep, cam, C, t_s, rng, pose_at)
            if cc.noise_sigma_dn > 0 or cc.blur_sigma_px > 0 or cc.jpeg_quality > 0:
                rgb = apply_effects(rgb, rng, cc.noise_sigma_dn, cc.blur_sigma_px, cc.jpeg_quality)
        return Frame(rgb, dep if depth else None, cam, C, self.camera.K.copy(), self.camera.dist_coeffs.copy(), t_s,
                     exposure_s=T, sun_az_el_rad=sun)

    def render_time(self, truth, t_s: float, depth: bool = True) -> Frame:
        """Render the frame at scenario time ``t_s`` (s) of the truth trajectory (interpolated pose,
        true camera mount), through the frame cache."""
        pos, C_ec = camera_pose(truth, float(t_s), self.camera)
        t0, t1 = float(truth.t_s[0]), float(truth.t_s[-1])

        def pose_at(t):
            return camera_pose(truth, min(max(float(t), t0), t1), self.camera)

        return self.render(pos, C_ec, t_s=float(t_s), depth=depth, pose_at=pose_at)

    def uncached_times(self, truth, times_s, depth: bool = False) -> list[float]:
        """The times of ``times_s`` (M,) s whose clean frame (with its depth when ``depth`` or the
        image chain needs it) the frame cache lacks; all of them without a cache. Reads only the
        archives' directories."""
        times = [float(t) for t in np.asarray(times_s, float)]
        if self.frame_cache is None:
            return times
        need_depth = depth or (self.effects and self._post and self._post_needs_depth)
        missing = []
        for t in times:
            pos, C_ec = camera_pose(truth, t, self.camera)
            p = self.frame_cache.path(self.frame_key(pos, C_ec, t))
            try:
                with np.load(p, allow_pickle=False) as z:
                    ok = RGB_MEMBER in z.files and (not need_depth or DEPTH_MEMBER in z.files)
            except (OSError, ValueError, zipfile.BadZipFile):
                ok = False
            if not ok:
                missing.append(t)
        return missing

    def frame_times(self, truth) -> np.ndarray:
        """Frame times (s) at the camera's ``frame_rate_hz`` over the trajectory."""
        dt = 1.0 / self.camera_config.frame_rate_hz
        n = int(np.floor((truth.t_s[-1] - truth.t_s[0]) / dt + 1e-9)) + 1
        return truth.t_s[0] + dt * np.arange(n)

    def cache_stats(self) -> dict | None:
        """Hits, misses, rejected (corrupt) and written frames of the cache, with its folder; None without one."""
        if self.frame_cache is None:
            return None
        return {"dir": str(self.frame_cache.root), **self.frame_cache.stats.as_dict()}

    def close(self):
        if self.frame_cache is not None:
            st = self.frame_cache.stats
            if st.hits or st.misses:
                log.info("frame cache %s: %d hits, %d misses (%d corrupt), %d written", self.frame_cache.root,
                         st.hits, st.misses, st.rejected, st.written)
        self.tiles.close()
