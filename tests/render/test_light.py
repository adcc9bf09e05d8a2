"""The sun at render time (oins.render.sun, .lighting): the shading follows the solar azimuth of the
frame's UTC time; the frame cache's key follows the sun; night is refused quietly (a warning)."""

import dataclasses
import datetime as dt
import logging
import math

import numpy as np
import pytest

from oins import earth
from oins.render.renderer import ScenarioRenderer
from oins.render.sun import clear_sky_irradiance, sun_az_el_rad

#: 08:00 and 16:00 local solar-ish time (UTC+3) at the demo's place (45 N, 45 E), 13 Sep 2018.
MORNING = dt.datetime(2018, 9, 13, 5, 0, tzinfo=dt.timezone.utc)
AFTERNOON = dt.datetime(2018, 9, 13, 13, 0, tzinfo=dt.timezone.utc)


def _at(sc, when, **light):
    upd = {"route": sc.route.model_copy(update={"start_time_utc": when})}
    if light:
        from oins.render.config import LightConfig

        upd["light"] = LightConfig(**light)
    return sc.model_copy(update=upd)


@pytest.fixture(scope="module")
def small_demo(demo_scenario):
    from oins.render.config import CameraConfig

    cam = CameraConfig(width_px=240, height_px=180, hfov_deg=64.0)
    return demo_scenario.model_copy(update={"camera": cam})


@pytest.fixture(scope="module")
def pose(small_demo, demo_truth_coarse):
    from oins.render.pose import camera_pose

    r = ScenarioRenderer(small_demo, effects=False)
    try:
        return camera_pose(demo_truth_coarse, 120.0, r.camera)
    finally:
        r.close()


def _shading(r, pose, t_s):
    """Clean lit frame / bare albedo frame at ``pose`` and scenario time ``t_s`` (the albedo cancels),
    with the ground's plane slopes (dh/dx east, dh/dy north, over the mesh's 2 x 32 m) under each pixel."""
    if True:
        pos, C = pose
        lit, dep = r.render_clean(pos, C, depth=True, t_s=t_s)
        bare, _ = r.tiles.render(r.visible_tiles(pos, C), pos, C, light=None)
        rays = r.pixel_rays_c()
        X_e = pos + (rays.reshape(-1, 3) * dep.reshape(-1, 1)) @ C.T
        lat, lon, _ = earth.ecef_to_geodetic(X_e[:, 0], X_e[:, 1], X_e[:, 2], ellipsoid=r.terrain.ellipsoid)
        x, y = r.terrain.geodetic_to_plane(lat, lon)
        d = r.terrain.config.mesh_spacing_m
        gx = (r.terrain.height_m(x + d, y) - r.terrain.height_m(x - d, y)) / (2 * d)
        gy = (r.terrain.height_m(x, y + d) - r.terrain.height_m(x, y - d)) / (2 * d)
        g = bare.astype(float).mean(axis=2).ravel()
        s = lit.astype(float).mean(axis=2).ravel() / np.maximum(g, 1.0)
        ok = (dep.ravel() > 0) & (g > 25) & (lit.max(axis=2).ravel() < 250)
        return s[ok], gx[ok], gy[ok]


def _fitted_sun_azimuth(s, gx, gy):
    """Lambert: s = a (sin el - cos el (gx sin az + gy cos az)) / |n| + sky, linear in the slopes where
    they are gentle (below 15 deg: no slope turns away from a sun above 15 deg, nothing self-shadowed)
    and the pixel is sunlit; the azimuth of the brightness gradient against the slope is the sun's."""
    sunlit = (s > 0.7 * np.median(s)) & (np.hypot(gx, gy) < math.tan(math.radians(15.0)))
    A = np.column_stack([np.ones(sunlit.sum()), gx[sunlit], gy[sunlit]])
    coef, *_ = np.linalg.lstsq(A, s[sunlit], rcond=None)
    return math.atan2(-coef[1], -coef[2]) % (2 * math.pi)


def test_shading_direction_follows_the_solar_azimuth(small_demo, pose):
    """Frames at 08:00 and 16:00 local time over the same ground: the brightness grows towards the
    sun's azimuth (within 3 deg of astral's), so the two frames light opposite sides of the ridges."""
    fits = {}
    r = ScenarioRenderer(_at(small_demo, MORNING), effects=False)
    for name, when in (("morning", MORNING), ("afternoon", AFTERNOON)):
        s, gx, gy = _shading(r, pose, (when - MORNING).total_seconds())
        assert len(s) > 5000
        lat, lon = math.radians(45.03), math.radians(45.03)
        az, el = sun_az_el_rad(lat, lon, when)
        assert el > math.radians(15)  # both are daylight frames
        fitted = _fitted_sun_azimuth(s, gx, gy)
        err = (fitted - az + math.pi) % (2 * math.pi) - math.pi
        assert abs(err) < math.radians(3.0), (name, math.degrees(fitted), math.degrees(az))
        fits[name] = (s, gx, gy)
    r.close()
    # opposite sides: east-facing slopes (dh/dx < 0) are brighter than west-facing ones in the
    # morning, darker in the afternoon
    s_m, gx, _ = fits["morning"]
    s_a, gx_a, _ = fits["afternoon"]
    east, west = gx < -0.05, gx > 0.05
    assert east.sum() > 200 and west.sum() > 200
    assert np.median(s_m[east]) > 1.1 * np.median(s_m[west])
    east_a, west_a = gx_a < -0.05, gx_a > 0.05
    assert np.median(s_a[west_a]) > 1.1 * np.median(s_a[east_a])


def test_frame_key_follows_the_sun_and_not_the_sensor(small_demo, pose):
    """The clean frame's cache key holds the sun's time grid point and the [light] keys; the sensor's
    keys (applied after the cache) and the noise seed are not in it."""
    from oins.render.config import CameraConfig

    pos, C = pose

    def key(sc, t_s=0.0, seed=None):
        r = ScenarioRenderer(sc, seed=seed)
        try:
            return r.frame_key(pos, C, t_s)
        finally:
            r.close()

    base = _at(small_demo, MORNING)
    k0 = key(base)
    assert key(base, t_s=59.0) == k0  # the same minute: the same sun
    assert key(base, t_s=61.0) != k0
    assert key(_at(small_demo, AFTERNOON)) != k0
    assert key(_at(small_demo, MORNING, turbidity=0.6)) != k0
    assert key(_at(small_demo, MORNING, shadow_range_m=1000.0)) != k0
    assert key(_at(small_demo, MORNING, model="baked")) != k0
    noisy = base.model_copy(update={"camera": base.camera.model_copy(update={"read_noise_e": 9.0, "full_well_e": 5000.0})})
    assert isinstance(noisy.camera, CameraConfig)
    assert key(noisy) == k0
    assert key(base, seed=99) == k0


def test_night_is_a_warning_not_an_error(small_demo, caplog):
    night = _at(small_demo, dt.datetime(2018, 9, 13, 21, 0, tzinfo=dt.timezone.utc))
    with caplog.at_level(logging.WARNING, logger="oins.render.renderer"):
        r = ScenarioRenderer(night)
        r.close()
    assert any("below the horizon" in m for m in caplog.messages)


def test_builtin_scenarios_start_in_daylight():
    from oins.scenarios.schema import builtin_names, load_scenario

    for name in builtin_names():
        sc = load_scenario(name)
        w = sc.route.waypoints[0]
        _, el = sun_az_el_rad(math.radians(w.lat_deg), math.radians(w.lon_deg), sc.route.start_time_utc)
        assert el > math.radians(10), name


def test_clear_sky_irradiance():
    """Direct beam tau^m (1 at the zenith outside the air), diffuse from Liu & Jordan, nothing at night."""
    e_b, e_d = clear_sky_irradiance(math.pi / 2, 0.7)
    assert e_b == pytest.approx(0.7, rel=2e-3) and e_d == pytest.approx(0.271 - 0.294 * e_b, rel=1e-6)
    low_b, _ = clear_sky_irradiance(math.radians(10), 0.7)
    assert low_b < 0.2
    assert clear_sky_irradiance(math.radians(-5), 0.7) == (0.0, 0.0)


def test_cast_shadows_per_texel_match_a_ray_march():
    """The shadow scan (a running maximum along rows towards the sun, oins.render.lighting) against a
    ray march from each texel in 1 m steps over the same heights, for a knoll and a ridge under a
    low sun: the same share of the sun's disc but on a texel or so of the shadow's edge, so the
    edge follows the relief and not the 32 m mesh."""
    from scipy.ndimage import map_coordinates

    from oins.render.lighting import SUN_DISC_RAD, _sun_lit

    t, s = 8.0, 2048.0
    fx0 = fy0 = -1024.0 + 0.5 * t
    fx = fx0 + t * np.arange(int(4096 / t))
    X, Y = np.meshgrid(fx, fx)  # rows northwards
    H = (200.0 + 300.0 * np.exp(-((X - 1500.0) ** 2 + (Y - 1700.0) ** 2) / (2 * 180.0 ** 2))
         + 150.0 * np.exp(-((X - 0.6 * Y - 300.0) ** 2) / (2 * 120.0 ** 2)))
    az, el = math.radians(130.0), math.radians(18.0)  # the sun in the south-east, low
    ux, uy = math.sin(az), math.cos(az)
    reach = 1500.0
    tx = (np.arange(int(s / t)) + 0.5) * t
    ty = s - (np.arange(int(s / t)) + 0.5) * t
    lit = _sun_lit(H.astype(np.float32), fx0, fy0, t, 0.0, 0.0, s, ux, uy, el, reach, tx, ty)

    rng = np.random.default_rng(3)
    i, j = rng.integers(0, len(ty), 1500), rng.integers(0, len(tx), 1500)
    px, py = tx[j], ty[i]
    d = np.arange(1.0, reach + 1.0, 1.0)
    cx = (px[:, None] + d * ux - fx0) / t
    cy = (py[:, None] + d * uy - fy0) / t
    hk = map_coordinates(H, [cy.ravel(), cx.ravel()], order=1, mode="nearest").reshape(cx.shape)
    h0 = map_coordinates(H, [(py - fy0) / t, (px - fx0) / t], order=1, mode="nearest")
    horizon = np.arctan(((hk - h0[:, None]) / d).max(axis=1))
    want = np.clip(0.5 + (el - horizon) / SUN_DISC_RAD, 0.0, 1.0)
    got = lit[i, j]
    shadowed = want < 0.5
    assert 0.1 < shadowed.mean() < 0.6  # the knoll and the ridge cast shadows on the tile
    # measured: 0.13 % of the texels on the other side of 0.5, mean |difference| 0.0015
    assert np.mean(np.abs(got - want) > 0.5) < 0.01
    assert np.mean(np.abs(got - want)) < 0.01


def test_light_maps_of_neighbour_tiles_meet_at_their_edge(demo_scenario):
    """The light maps of two neighbouring tiles (normals of the interpolated heights with the
    neighbours' vertices, shadows over a mosaic) continue across their shared edge: the change of
    the step from texel to texel across the edge is no larger than beside it, inside the tiles
    (measured: 0.0019-0.0022 across, 0.0017-0.0021 beside, north-south)."""
    from oins.render.lighting import tile_light

    r = ScenarioRenderer(_at(demo_scenario, MORNING), effects=False)
    try:
        T = r.terrain
        when = r.sun_time_utc(0.0)
        for a, b in (((0, 0), (1, 0)), ((0, 0), (0, 1))):
            la = tile_light(T, T.tile(*a), when, r.light_config).light_map.astype(np.float64)
            lb = tile_light(T, T.tile(*b), when, r.light_config).light_map.astype(np.float64)
            if b[1] == a[1]:  # b east of a: six texel columns westwards of the edge, six eastwards
                lines = [la[:, k] for k in range(-6, 0)] + [lb[:, k] for k in range(6)]
            else:  # b north of a: a's first rows (its north edge), then b's last (its south edge)
                lines = [la[k] for k in range(5, -1, -1)] + [lb[-1 - k] for k in range(6)]
            curv = np.abs(np.diff(np.stack(lines), n=2, axis=0)).mean(axis=1)  # 10 positions, 4 and 5 at the edge
            across, beside = curv[4:6].mean(), np.delete(curv, [4, 5]).mean()
            assert across < 1.5 * beside + 1e-4, (a, b, curv)
    finally:
        r.close()
