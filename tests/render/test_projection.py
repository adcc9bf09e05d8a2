"""The renderer, the projection function and the ray caster agree (issue 5, first "Done when").

* A white square on black: the centroid of its rendered pixels equals the centroid of its
  projected outline (world_to_pixel) to a few hundredths of a pixel, for an oblique camera
  (a half-pixel convention error or a flipped axis would show as >= 0.5 px).
* 1000 random visible points on the terrain mesh: the rendered depth at their projected
  pixel, and the ray cast through that pixel, agree with the projected depth / range
  within 0.1 %; the ray-cast point projects back within 0.5 px.
"""

import math

import numpy as np
import pytest

from oins import earth
from oins.render.camera import PinholeCamera
from oins.render.pose import world_to_pixel
from oins.render.renderer import TileRenderer
from oins.terrain.tiles import Tile, grid_faces


def bilinear(img, uv):
    """Bilinear sample of an (H, W) image at (N, 2) pixel coordinates (pixel centres at integers)."""
    u, v = uv[:, 0], uv[:, 1]
    u0 = np.clip(np.floor(u).astype(int), 0, img.shape[1] - 2)
    v0 = np.clip(np.floor(v).astype(int), 0, img.shape[0] - 2)
    a, b = u - u0, v - v0
    return (img[v0, u0] * (1 - a) * (1 - b) + img[v0, u0 + 1] * a * (1 - b) + img[v0 + 1, u0] * (1 - a) * b
            + img[v0 + 1, u0 + 1] * a * b), np.stack([img[v0, u0], img[v0, u0 + 1], img[v0 + 1, u0],
                                                     img[v0 + 1, u0 + 1]], 1)


def _polygon_centroid(p):
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    a = c.sum() / 2
    return np.array([((x + xn) * c).sum(), ((y + yn) * c).sum()]) / (6 * a)


def test_marker_centroid_matches_projection():
    lat, lon = math.radians(45.0), math.radians(45.0)
    C_en = earth.C_en(lat, lon)
    origin = np.array(earth.geodetic_to_ecef(lat, lon, 100.0))
    side = 240.0
    corners_t = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float) * side / 2 + [350.0, -200.0, 0]
    tile = Tile((0, 0), 0.0, 0.0, side, origin, C_en, corners_t[[0, 1, 3, 2]], np.zeros(4), np.zeros(4),
                np.zeros(4), grid_faces(2), np.array([[0, 0], [1, 0], [0, 1], [1, 1]], np.float32),
                np.full((8, 8, 3), 255, np.uint8), np.zeros((8, 8), np.uint8))
    cam = PinholeCamera()
    # camera 4000 m above, yawed 30 deg and tilted 10 deg
    from scipy.spatial.transform import Rotation

    C_nc = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]]) @ Rotation.from_euler("zx", [30, 10], degrees=True).as_matrix()
    C_ec = C_en @ C_nc
    cam_pos = origin + C_en @ [0.0, 0.0, 4000.0]
    tr = TileRenderer(cam)
    try:
        rgb, depth = tr.render([tile], cam_pos, C_ec)
    finally:
        tr.close()
    mask = rgb[:, :, 0] > 127
    assert 500 < mask.sum() < 20000
    vv, uu = np.nonzero(mask)
    rendered = np.array([uu.mean(), vv.mean()])
    uv, z = world_to_pixel(origin + corners_t @ C_en.T, cam_pos, C_ec, cam)
    expected = _polygon_centroid(uv)
    assert np.abs(rendered - expected).max() < 0.05
    # depth of the marker pixels equals the projected depth of the plane there
    d_exp, _ = bilinear(np.where(mask, depth, 0.0).astype(np.float64), expected[None])
    assert d_exp[0] == pytest.approx(np.mean(z), rel=2e-3)


def _random_surface_points(tiles, rng, n):
    pts = []
    for _ in range(n):
        t = tiles[rng.integers(len(tiles))]
        f = t.faces[rng.integers(len(t.faces))]
        a, b = rng.uniform(size=2)
        if a + b > 1:
            a, b = 1 - a, 1 - b
        v = t.vertices_t_m[f]
        pts.append(t.origin_e_m + t.C_et @ (v[0] + a * (v[1] - v[0]) + b * (v[2] - v[0])))
    return np.array(pts)


def test_1000_visible_points_agree(demo_renderer, demo_raycaster, demo_frame):
    f, cam = demo_frame, demo_renderer.camera
    rng = np.random.default_rng(5)
    tiles = demo_renderer.visible_tiles(f.cam_pos_e_m, f.C_ec)
    cand = _random_surface_points(tiles, rng, 6000)
    vis = demo_raycaster.visible(cand, f.cam_pos_e_m, f.C_ec, cam, margin_px=1.0)
    pts = cand[vis][:1000]
    assert len(pts) == 1000
    uv, depth = world_to_pixel(pts, f.cam_pos_e_m, f.C_ec, cam)
    rng_m = np.linalg.norm(pts - f.cam_pos_e_m, axis=1)
    # depth buffer at the projected pixel
    d_buf, corners = bilinear(f.depth_m.astype(np.float64), uv)
    assert (corners > 0).all()
    edge = corners.max(1) - corners.min(1) > 0.01 * depth  # occlusion edges: bilinear mixes two surfaces
    assert edge.sum() < 10
    rel = np.abs(d_buf - depth) / depth
    assert rel[~edge].max() < 1e-3
    # the ray cast through the projected pixel hits the point
    hit_pts, hit = demo_raycaster.cast(f.cam_pos_e_m, f.C_ec, uv, cam)
    assert hit.all()
    hit_rng = np.linalg.norm(hit_pts - f.cam_pos_e_m, axis=1)
    assert (np.abs(hit_rng - rng_m) / rng_m).max() < 1e-3
    assert (np.linalg.norm(hit_pts - pts, axis=1) / rng_m).max() < 1e-3
    uv2, _ = world_to_pixel(hit_pts, f.cam_pos_e_m, f.C_ec, cam)
    assert np.abs(uv2 - uv).max() < 0.5


def test_depth_buffer_equals_raycast_depth_image(demo_renderer, demo_raycaster, demo_frame):
    f = demo_frame
    d_rc = demo_raycaster.depth_image(f.cam_pos_e_m, f.C_ec, demo_renderer.camera)
    both = (d_rc > 0) & (f.depth_m > 0)
    assert both.mean() > 0.999
    err = np.abs(f.depth_m - d_rc)[both]
    assert np.median(err) < 0.05  # m
    assert np.quantile(err / d_rc[both], 0.999) < 1e-3


def test_visibility_and_occlusion(demo_renderer, demo_raycaster, demo_frame):
    f, cam = demo_frame, demo_renderer.camera
    uv = np.array([[100.0, 100.0], [320.0, 240.0], [500.0, 400.0]])
    pts, hit = demo_raycaster.cast(f.cam_pos_e_m, f.C_ec, uv, cam)
    assert hit.all()
    d = (pts - f.cam_pos_e_m) / np.linalg.norm(pts - f.cam_pos_e_m, axis=1, keepdims=True)
    behind = pts + 50.0 * d  # under the surface, on the same line of sight
    assert demo_raycaster.visible(pts, f.cam_pos_e_m, f.C_ec, cam).all()
    assert not demo_raycaster.visible(behind, f.cam_pos_e_m, f.C_ec, cam).any()
    assert demo_raycaster.occluded(behind, f.cam_pos_e_m).all()
    assert not demo_raycaster.occluded(pts, f.cam_pos_e_m).any()
    # outside the image or behind the camera: not visible
    outside = f.cam_pos_e_m - 1000.0 * f.C_ec[:, 2]
    assert not demo_raycaster.visible(outside[None], f.cam_pos_e_m, f.C_ec, cam)[0]
