"""Rendering speed on the default terrain (the demo scenario), printed as ms per frame.

For 640 x 480 and 1920 x 1280 (the seed's TV channel):

* ``oins``: :meth:`ScenarioRenderer.render_time` with everything on (the sun's light per texel,
  aerial perspective, vignetting, auto exposure, motion blur, shot and read noise; colour +
  depth, tile selection, frustum culling, per-tile float64 poses), tiles and their light built;
* ``oins clean``: the lit render alone (:meth:`ScenarioRenderer.render_clean`, no cache);
* ``bare pyrender``: ``OffscreenRenderer.render`` of a scene holding the same tile meshes,
  only the camera node moved (what the renderer costs at least);
* ``open3d ray-cast depth``: :meth:`TerrainRaycaster.depth_image` (one ray per pixel) and
  a bare ``RaycastingScene.cast_rays`` of the same rays;
* the tile build time (mesh + texture) at the texel size the camera uses, and the time to light
  a tile (normals, cast shadows: done once per tile and ``[light] sun_step_s``);
* the agreement of the depth buffer with the ray cast (median / 99.9 % of |difference|).

The four are timed interleaved frame by frame (so that other load on a shared machine
hits them alike) and the medians printed.

Run: ``PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/render.py [--frames N]``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import numpy as np  # noqa: E402

from oins.render.config import CameraConfig  # noqa: E402
from oins.render.pose import camera_pose  # noqa: E402
from oins.render.renderer import G_CV_TO_GL, ScenarioRenderer, tile_mesh  # noqa: E402
from oins.scenarios.schema import load_scenario  # noqa: E402
from oins.scenarios.trajectory import generate  # noqa: E402
from oins.terrain.raycast import TerrainRaycaster  # noqa: E402


def bench(width, height, frames, truth, sc):
    cam_cfg = CameraConfig(width_px=width, height_px=height)
    scn = sc.model_copy(update={"camera": cam_cfg})
    r = ScenarioRenderer(scn)
    times = 100.0 + 0.5 * np.arange(frames + 1)
    poses = [camera_pose(truth, float(t), r.camera) for t in times]
    # build every tile the frames need (timed separately)
    keys = sorted({k for p, C in poses for k in r.terrain.tiles_for_view(p, C, r.camera)})
    t0 = time.perf_counter()
    tiles = [r.terrain.tile(*k) for k in keys]
    build_ms = 1000.0 * (time.perf_counter() - t0) / len(tiles)
    tris = sum(len(t.faces) for t in tiles)
    t0 = time.perf_counter()
    for t in tiles:
        r.tile_light(t, float(times[0]))
    light_ms = 1000.0 * (time.perf_counter() - t0) / len(tiles)

    # bare pyrender: same meshes, fixed world (ECEF axes at the first camera), only the camera moves
    pr = r.tiles.pyrender
    K = r.camera.K
    scene = pr.Scene(bg_color=[0, 0, 0, 1], ambient_light=[1, 1, 1])
    origin = poses[0][0]
    for t in tiles:
        pose = np.eye(4)
        pose[:3, :3] = t.C_et
        pose[:3, 3] = t.origin_e_m - origin
        scene.add(tile_mesh(pr, t), pose=pose)
    cam_node = scene.add(pr.IntrinsicsCamera(K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, znear=100.0, zfar=2e5))
    gl = pr.OffscreenRenderer(width, height)

    def bare(i):
        p, C = poses[i % len(poses)]
        cp = np.eye(4)
        cp[:3, :3] = C @ G_CV_TO_GL
        cp[:3, 3] = p - origin
        scene.set_pose(cam_node, cp)
        return gl.render(scene, flags=pr.RenderFlags.FLAT)

    rc = TerrainRaycaster(r.terrain)
    uu, vv = np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))
    rays_c = r.camera.pixel_rays(np.stack([uu.ravel(), vv.ravel()], 1))
    o3d = rc._o3d

    def bare_cast(i):
        p, C = poses[i % len(poses)]
        d = rays_c @ C.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rays = o3d.core.Tensor(np.concatenate([np.broadcast_to(p - rc._origin_e_m, d.shape), d], 1).astype(np.float32))
        return rc._scene.cast_rays(rays)

    # interleaved, so that other load on the machine hits both alike; medians
    timings = {"oins": [], "clean": [], "bare": [], "rc": [], "o3d": []}
    fns = {"oins": lambda i: r.render_time(truth, float(times[i % len(times)])),
           "clean": lambda i: r.render_clean(*poses[i % len(poses)], t_s=float(times[i % len(times)])),
           "bare": bare,
           "rc": lambda i: rc.depth_image(*poses[i % len(poses)], r.camera), "o3d": bare_cast}
    for key in fns:
        fns[key](0)  # warm up (uploads, scene build)
    for i in range(frames):
        for key, fn in fns.items():
            if key in ("rc", "o3d") and i % 4:
                continue
            t0 = time.perf_counter()
            fn(i)
            timings[key].append(1000.0 * (time.perf_counter() - t0))
    gl.delete()
    oins_ms, clean_ms, bare_ms, rc_ms, o3d_ms = (float(np.median(timings[k]))
                                                 for k in ("oins", "clean", "bare", "rc", "o3d"))

    f = r.render(*poses[0])
    dr = rc.depth_image(*poses[0], r.camera)
    both = (f.depth_m > 0) & (dr > 0)
    err = np.abs(f.depth_m - dr)[both]
    r.close()
    return dict(width=width, height=height, oins_ms=oins_ms, clean_ms=clean_ms, light_ms=light_ms, bare_ms=bare_ms, rc_ms=rc_ms, o3d_ms=o3d_ms,
                build_ms=build_ms, tiles=len(tiles), tris=tris, texel=r.terrain.texel_m,
                err_med=float(np.median(err)), err_999=float(np.quantile(err, 0.999)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--sizes", default="640x480,1920x1280")
    args = ap.parse_args()
    sc = load_scenario("demo")
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=130.0)
    print(f"default terrain (demo scenario, seed {sc.seed}), poses t = 100 s + 0.5 s steps, {args.frames} frames, "
          f"PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')}")
    for size in args.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        b = bench(w, h, args.frames, truth, sc)
        print(f"{w}x{h}: oins {b['oins_ms']:.1f} ms/frame (light + air + sensor, colour+depth) | lit render alone "
              f"{b['clean_ms']:.1f} ms | bare pyrender {b['bare_ms']:.1f} ms "
              f"| overhead x{b['oins_ms'] / b['bare_ms']:.2f} (lit render alone x{b['clean_ms'] / b['bare_ms']:.2f}) | open3d ray-cast depth {b['rc_ms']:.1f} ms "
              f"(bare cast_rays {b['o3d_ms']:.1f} ms)")
        print(f"    {b['tiles']} tiles, {b['tris'] / 1e6:.2f} M triangles in the scene, texel {b['texel']:g} m, "
              f"tile build {b['build_ms']:.0f} ms/tile, tile light {b['light_ms']:.0f} ms/tile; |depth buffer - ray cast| median {1000 * b['err_med']:.1f} mm, "
              f"99.9 % {1000 * b['err_999']:.1f} mm")


if __name__ == "__main__":
    main()
