"""A 200 km route (the seed's) renders tile by tile: bounded tile cache and GL scene, memory < 4 GB."""

import math
import resource

import numpy as np
from geographiclib.geodesic import Geodesic

from oins import earth
from oins.render.config import CameraConfig
from oins.render.pose import camera_pose_from_body
from oins.render.renderer import ScenarioRenderer
from oins.rotations import C_nb_from_euler
from oins.terrain.config import TerrainConfig


def _route_poses(sc, every_m):
    ell = earth.get_ellipsoid(sc.route.ellipsoid)
    geod = Geodesic(ell.a_m, ell.f)
    wps = sc.route.waypoints
    out = []
    for a, b in zip(wps[:-1], wps[1:]):
        line = geod.InverseLine(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        for s in np.arange(0.0, line.s13, every_m):
            g = line.Position(s)
            lat, lon = math.radians(g["lat2"]), math.radians(g["lon2"])
            C_eb = earth.C_en(lat, lon) @ C_nb_from_euler(0.0, 0.0, math.radians(g["azi2"]))
            out.append((np.array(earth.geodetic_to_ecef(lat, lon, a.h_m, ell)), C_eb))
    return out


def test_200km_route_renders_with_bounded_memory(seed_male):
    sc = seed_male.model_copy(update={
        "terrain": TerrainConfig(tile_size_m=4096.0, texel_m=128.0, mesh_spacing_m=512.0, max_tiles=16),
        "camera": CameraConfig(width_px=320, height_px=240)})
    poses = _route_poses(sc, 2000.0)
    assert len(poses) > 100  # about 200 km
    r = ScenarioRenderer(sc)
    try:
        gl_max = cache_max = 0
        for pos, C_eb in poses:
            cam_pos, C_ec = camera_pose_from_body(pos, C_eb, r.camera)
            f = r.render(cam_pos, C_ec)
            assert (f.depth_m > 0).mean() > 0.99  # terrain under the whole frame, every frame
            gl_max = max(gl_max, r.tiles.gl_tile_count)
            cache_max = max(cache_max, len(r.terrain.cached_indices()))
    finally:
        r.close()
    assert r.terrain.tiles_built > 50 and r.terrain.tiles_evicted > 30
    assert cache_max <= 16 and gl_max <= 16
    rss_now = int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    assert rss_now < 4e9 and peak < 4e9
