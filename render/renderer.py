"""Off-screen rendering of the terrain tiles (pyrender on OSMesa), colour and depth.

Precision: the GL "world" is the camera frame itself. Each tile's model matrix is
``T_gl,t = [G C_ec^T C_et | G C_ec^T (o_t - cam)]`` computed in float64 (``G = diag(1, -1, -1)``
turns OpenCV camera axes into OpenGL's), so float32 in the GPU pipeline only ever sees
tile-local vertices (< 3 km) and camera-relative offsets (< 30 km): sub-millimetre.
Projection: ``pyrender.IntrinsicsCamera(fx, fy, cx + 0.5, cy + 0.5)`` reproduces the
OpenCV pixel convention of :class:`oins.render.camera.PinholeCamera` exactly (GL pixel
centres sit at half-integers). Depth is pyrender's linearised depth buffer: z_c, m, 0
where no terrain is hit.
Shading: flat (unlit, ``RenderFlags.FLAT``), the hill-shade is baked into the texture;
``metallicFactor = 0``; the texture is mip-mapped (no aliasing at 8 m pixels).
Distortion: a distorted camera is rendered as a pinhole image on a canvas that covers
the distorted field of view, then resampled (colour bilinear, depth nearest).
"""

from __future__ import annotations

import logging
import os
import weakref
import zlib
from dataclasses import dataclass

import numpy as np

from oins.errors import OinsError
from oins.render.camera import PinholeCamera
from oins.render.effects import apply_effects
from oins.render.pose import camera_pose

log = logging.getLogger(__name__)

#: OpenCV camera axes -> OpenGL camera axes (x right, y up, z backwards).
G_CV_TO_GL = np.diag([1.0, -1.0, -1.0])


@dataclass
class Frame:
    """One rendered frame.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth_m : (H, W) float32, z_c depth along the optical axis, m (0 where no terrain)
    cam_pos_e_m : (3,) float64 ECEF camera centre, m
    C_ec : (3, 3) float64 camera -> ECEF
    K : (3, 3) float64 intrinsics
    dist_coeffs : (5,) float64
    t_s : float or None, scenario time of the frame
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    cam_pos_e_m: np.ndarray
    C_ec: np.ndarray
    K: np.ndarray
    dist_coeffs: np.ndarray
    t_s: float | None = None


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


def tile_mesh(pyrender, tile):
    """A pyrender Mesh of a tile (float32 positions in the tile frame, flat textured material)."""
    from pyrender.constants import GLTF

    tex = pyrender.Texture(
        source=tile.texture, source_channels="RGB",
        sampler=pyrender.Sampler(magFilter=GLTF.LINEAR, minFilter=GLTF.LINEAR_MIPMAP_LINEAR,
                                 wrapS=GLTF.CLAMP_TO_EDGE, wrapT=GLTF.CLAMP_TO_EDGE))
    mat = pyrender.MetallicRoughnessMaterial(baseColorTexture=tex, metallicFactor=0.0, roughnessFactor=1.0,
                                             baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=False)
    prim = pyrender.Primitive(positions=tile.vertices_t_m.astype(np.float32), indices=tile.faces,
                              texcoord_0=tile.uv, material=mat, mode=GLTF.TRIANGLES)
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
        try:
            self.gl = pr.OffscreenRenderer(cw, ch)
        except Exception as exc:  # the GL platform failing is an environment problem, say so plainly
            raise OinsError(f"cannot create an off-screen OpenGL context ({backend}): {exc}; "
                            "install libosmesa6 and set PYOPENGL_PLATFORM=osmesa") from exc
        # delete the GL context before interpreter shutdown (pyrender's __del__ would run too late)
        self._finalizer = weakref.finalize(self, _delete_gl, self.gl)
        self._nodes: dict = {}  # tile index -> node, in least-recently-used order
        self._remap = self._distortion_maps() if camera.distorted else None
        self.flags = pr.RenderFlags.FLAT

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
    def _node_for(self, tile):
        node = self._nodes.pop(tile.index, None)
        if node is None or node.mesh is None or node.mesh.primitives[0].positions.shape[0] != len(tile.vertices_t_m):
            node = self.scene.add(tile_mesh(self.pyrender, tile))
        self._nodes[tile.index] = node  # most recently used last
        return node

    def _evict(self):
        while len(self._nodes) > self.max_gl_tiles:
            key = next(iter(self._nodes))
            self.scene.remove_node(self._nodes.pop(key))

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

    def render(self, tiles, cam_pos_e_m, C_ec) -> tuple[np.ndarray, np.ndarray]:
        """Render ``tiles`` (list of :class:`oins.terrain.tiles.Tile`) from a camera pose.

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
            node = self._node_for(tile)
            pose = np.eye(4)
            pose[:3, :3] = G_CV_TO_GL @ R_ct
            pose[:3, 3] = G_CV_TO_GL @ t_c
            self.scene.set_pose(node, pose)
            wanted.add(tile.index)
        for key, node in self._nodes.items():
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
    height above the default terrain's valley floor (``K[0, 0]`` pixels per radian)."""
    from oins.terrain.config import TerrainConfig

    cfg = getattr(scenario, "terrain", None) or TerrainConfig()
    h = min(w.h_m for w in scenario.route.waypoints) - cfg.base_height_m - 0.5 * cfg.relief_m
    return max(h, 1.0) / camera.K[0, 0]


class ScenarioRenderer:
    """Renders a scenario's camera frames: terrain model + camera + renderer + effects.

    Parameters
    ----------
    scenario : oins.scenarios.schema.Scenario (its ``terrain``, ``camera``, ``seed``, ``route`` are used;
        absent sections take their defaults)
    seed : int, optional
        Run seed (default: the scenario's); the terrain uses ``[terrain] seed`` if given.
    camera : PinholeCamera, optional (default: from ``[camera]``)
    terrain : oins.terrain.tiles.TerrainModel, optional (default: from ``[terrain]``)
    effects : bool
        Apply the ``[camera]`` image effects (noise, blur, JPEG). Noise is drawn from a
        generator seeded by the run seed and the camera pose, so frames are reproducible.
    """

    def __init__(self, scenario, seed: int | None = None, camera: PinholeCamera | None = None, terrain=None,
                 effects: bool = True):
        from oins.render.config import CameraConfig
        from oins.terrain.tiles import TerrainModel

        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        self.camera_config = getattr(scenario, "camera", None) or CameraConfig()
        self.camera = camera if camera is not None else PinholeCamera.from_config(self.camera_config)
        self.terrain = terrain if terrain is not None else TerrainModel.from_scenario(
            scenario, seed, camera_gsd_m=nadir_gsd_m(self.camera, scenario))
        self.effects = effects
        cc = self.camera_config
        self.tiles = TileRenderer(self.camera, cc.znear_m, cc.zfar_m, max_gl_tiles=self.terrain.config.max_tiles,
                                  backend=cc.backend)

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def visible_tiles(self, cam_pos_e_m, C_ec):
        """The (built, cached) tiles that a camera pose may see."""
        return [self.terrain.tile(i, j) for i, j in self.terrain.tiles_for_view(cam_pos_e_m, C_ec, self.camera)]

    def render(self, cam_pos_e_m, C_ec, t_s: float | None = None) -> Frame:
        """Render the frame seen from ``cam_pos_e_m`` (3,) ECEF m with attitude ``C_ec`` (3, 3)."""
        cam = np.asarray(cam_pos_e_m, dtype=np.float64).copy()
        C = np.asarray(C_ec, dtype=np.float64).copy()
        rgb, depth = self.tiles.render(self.visible_tiles(cam, C), cam, C)
        cc = self.camera_config
        if self.effects and (cc.noise_sigma_dn > 0 or cc.blur_sigma_px > 0 or cc.jpeg_quality > 0):
            rng = np.random.default_rng([self.seed, zlib.crc32(b"camera-noise"),
                                         zlib.crc32(cam.tobytes() + C.tobytes())])
            rgb = apply_effects(rgb, rng, cc.noise_sigma_dn, cc.blur_sigma_px, cc.jpeg_quality)
        return Frame(rgb, depth, cam, C, self.camera.K.copy(), self.camera.dist_coeffs.copy(), t_s)

    def render_time(self, truth, t_s: float) -> Frame:
        """Render the frame at scenario time ``t_s`` (s) of the truth trajectory (interpolated pose)."""
        pos, C_ec = camera_pose(truth, float(t_s), self.camera)
        return self.render(pos, C_ec, t_s=float(t_s))

    def frame_times(self, truth) -> np.ndarray:
        """Frame times (s) at the camera's ``frame_rate_hz`` over the trajectory."""
        dt = 1.0 / self.camera_config.frame_rate_hz
        n = int(np.floor((truth.t_s[-1] - truth.t_s[0]) / dt + 1e-9)) + 1
        return truth.t_s[0] + dt * np.arange(n)

    def close(self):
        self.tiles.close()
