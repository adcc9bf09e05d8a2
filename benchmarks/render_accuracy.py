"""Ground-truth accuracy and frame statistics of the renderer (the figures behind issue 5's tests).

Prints, for the demo scenario's default terrain at t = 200 s (640 x 480):

* 1000 random visible mesh points: max |depth buffer - projected depth| / depth, max
  |ray-cast range - range| / range, max reprojection error of the ray-cast point (px);
* |depth buffer - ray-cast depth| over the whole frame (median, 99.9 %);
* the nadir swath at 4000 m over flat terrain, level and at 15 deg bank;
* Harris corners (cv2.cornerHarris blockSize 3, ksize 3, k 0.04, 5x5 maxima, R > 1e-6)
  on the default frame and on an all-water frame.

Run: ``PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/render_accuracy.py``
"""

from __future__ import annotations

import dataclasses
import math
import os

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from oins import earth  # noqa: E402
from oins.render.camera import sample_bilinear  # noqa: E402
from oins.render.pose import world_to_pixel  # noqa: E402
from oins.render.renderer import ScenarioRenderer  # noqa: E402
from oins.rotations import C_nb_from_euler  # noqa: E402
from oins.scenarios.schema import load_scenario, parse_scenario  # noqa: E402
from oins.scenarios.trajectory import generate  # noqa: E402
from oins.terrain.config import TerrainConfig  # noqa: E402
from oins.terrain.raycast import TerrainRaycaster  # noqa: E402


def harris_count(rgb):
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    R = cv2.cornerHarris(grey, 3, 3, 0.04)
    peak = cv2.dilate(R, np.ones((5, 5), np.uint8))
    return int(((R == peak) & (R > 1e-6)).sum())


def main():
    sc = load_scenario("demo")
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1))
    r = ScenarioRenderer(sc)
    f = r.render_time(truth, 200.0)
    rc = TerrainRaycaster(r.terrain)
    rng = np.random.default_rng(5)
    tiles = r.visible_tiles(f.cam_pos_e_m, f.C_ec)
    pts = []
    while len(pts) < 1000:
        t = tiles[rng.integers(len(tiles))]
        tri = t.vertices_t_m[t.faces[rng.integers(len(t.faces))]]
        a, b = rng.uniform(size=2)
        if a + b > 1:
            a, b = 1 - a, 1 - b
        p = t.origin_e_m + t.C_et @ (tri[0] + a * (tri[1] - tri[0]) + b * (tri[2] - tri[0]))
        if rc.visible(p[None], f.cam_pos_e_m, f.C_ec, r.camera, margin_px=1.0)[0]:
            pts.append(p)
    pts = np.array(pts)
    uv, depth = world_to_pixel(pts, f.cam_pos_e_m, f.C_ec, r.camera)
    rel_depth = np.abs(sample_bilinear(f.depth_m, uv) - depth) / depth
    # occlusion edges: the 2x2 depth neighbourhood spans two surfaces, bilinear mixes them
    u0 = np.floor(uv[:, 0]).astype(int)
    v0 = np.floor(uv[:, 1]).astype(int)
    nb = np.stack([f.depth_m[v0, u0], f.depth_m[v0, u0 + 1], f.depth_m[v0 + 1, u0], f.depth_m[v0 + 1, u0 + 1]], 1)
    edge = np.ptp(nb, axis=1) > 0.01 * depth
    print(f"1000 visible points: {edge.sum()} at occlusion edges; elsewhere depth buffer vs projection max "
          f"{100 * rel_depth[~edge].max():.4f} %; {int((rel_depth > 1e-3).sum())} points above 0.1 %, all at edges: "
          f"{bool(edge[rel_depth > 1e-3].all())}")
    hit_pts, hit = rc.cast(f.cam_pos_e_m, f.C_ec, uv, r.camera)
    rng_m = np.linalg.norm(pts - f.cam_pos_e_m, axis=1)
    rel_rng = np.abs(np.linalg.norm(hit_pts - f.cam_pos_e_m, axis=1) - rng_m) / rng_m
    uv2, _ = world_to_pixel(hit_pts, f.cam_pos_e_m, f.C_ec, r.camera)
    print(f"1000 visible points: depth buffer vs projection max {100 * rel_depth.max():.4f} % "
          f"(median {100 * np.median(rel_depth):.5f} %), ray cast vs range max {100 * rel_rng.max():.4f} %, "
          f"reprojection max {np.abs(uv2 - uv).max():.2e} px")
    d_rc = rc.depth_image(f.cam_pos_e_m, f.C_ec, r.camera)
    both = (d_rc > 0) & (f.depth_m > 0)
    e = np.abs(f.depth_m - d_rc)[both]
    print(f"depth buffer - ray-cast depth image: median {1000 * np.median(e):.1f} mm, 99.9 % {1000 * np.quantile(e, 0.999):.1f} mm, "
          f"max {1000 * e.max():.1f} mm")
    n_land = harris_count(f.rgb)
    lake = sc.model_copy(update={"terrain": TerrainConfig(lake_fraction=1.0)})
    rw = ScenarioRenderer(lake)
    n_water = harris_count(rw.render_time(truth, 200.0).rgb)
    rw.close()
    print(f"Harris corners 640x480: default terrain {n_land}, all water {n_water} ({100 * n_water / n_land:.1f} %)")
    r.close()

    flat = parse_scenario({
        "name": "flat", "seed": 3, "route": {"ground_speed_kmh": 110.0, "waypoints": [
            {"lat_deg": 45.2, "lon_deg": 45.3, "h_m": 4000.0}, {"lat_deg": 45.3, "lon_deg": 45.3, "h_m": 4000.0}]},
        "terrain": {"relief_m": 0.0, "base_height_m": 0.0, "lake_fraction": 0.0, "river_width_m": 0.0,
                    "texel_m": 32.0, "mesh_spacing_m": 128.0}})
    rf = ScenarioRenderer(flat)
    rcf = TerrainRaycaster(rf.terrain)
    lat, lon = math.radians(45.2), math.radians(45.3)
    pos = np.array(earth.geodetic_to_ecef(lat, lon, 4000.0))
    for roll in (0.0, 15.0):
        C_ec = earth.C_en(lat, lon) @ C_nb_from_euler(math.radians(roll), 0.0, 0.0) @ rf.camera.C_bc
        p, _ = rcf.cast(pos, C_ec, np.array([[-0.5, 239.5], [639.5, 239.5]]), rf.camera)
        print(f"swath at 4000 m, 64 deg, bank {roll:4.1f} deg: {np.linalg.norm(p[1] - p[0]):.1f} m")
    rf.close()


if __name__ == "__main__":
    main()
