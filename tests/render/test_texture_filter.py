"""The tile textures' filter: a pixel averages the ground over about its own footprint, not twice it.

A white-noise texture of texels half a pixel, rendered unlit from the demo's height, against the
same texture integrated over square pixels (a box, the sensor's pixel: simulated in numpy): OpenGL's
default mip-map choice (the level whose texels match the pixel, filtered bilinearly and blended
with the next level) took 0.16 dex more power out of the frame's upper band (0.2..0.35 cycles/px,
against 0.04..0.12) than the pixel does; with the level-of-detail bias
:data:`oins.render.renderer.TEXTURE_LOD_BIAS` (-0.5) they differ by 0.02 dex (-0.75: 0.05, -1: 0.1).
"""

import dataclasses

import numpy as np
import pytest

from oins.terrain.spectrum import radial_power_spectrum

LOW, HIGH = (0.04, 0.12), (0.2, 0.35)


def band_ratio_dex(img):
    """log10 of the mean power in :data:`HIGH` over that in :data:`LOW` (cycles/px) of an image."""
    k, p = radial_power_spectrum(img, bins=24, k_lo=0.02, k_hi=0.5)
    hi = p[(k >= HIGH[0]) & (k <= HIGH[1])].mean()
    lo = p[(k >= LOW[0]) & (k <= LOW[1])].mean()
    return float(np.log10(hi / lo))


def box_pixels(rho, n_px, rng, sub=8):
    """(n_px, n_px) white texels of ``1 / rho`` px integrated over square pixels (``sub`` sub-samples a texel)."""
    import cv2

    step = int(round(sub * rho))  # sub-samples a pixel
    n_tex = n_px * step // sub + 2
    tex = rng.integers(0, 256, (n_tex, n_tex)).astype(np.float32)
    fine = cv2.resize(tex, None, fx=sub, fy=sub, interpolation=cv2.INTER_NEAREST)[3:3 + n_px * step, 3:3 + n_px * step]
    return fine.reshape(n_px, step, n_px, step).mean(axis=(1, 3))


@pytest.fixture(scope="module")
def white_frame(demo_scenario):
    """(rendered grey frame (H, W), pixel footprint / texel) of white-noise textures of half-pixel texels."""
    from oins.render.camera import PinholeCamera
    from oins.render.config import CameraConfig, LightConfig
    from oins.render.pose import camera_pose
    from oins.render.renderer import ScenarioRenderer, nadir_gsd_m
    from oins.scenarios.trajectory import generate
    from oins.terrain.config import TerrainConfig

    cam = CameraConfig(width_px=128, height_px=128, hfov_deg=40.0, sensor="off")
    base = demo_scenario.model_copy(update={"camera": cam, "light": LightConfig(model="baked")})
    gsd = nadir_gsd_m(PinholeCamera.from_config(cam), base)
    k = 4 * round(2048.0 / (0.5 * gsd) / 4)
    texel = 2048.0 / k
    sc = base.model_copy(update={"terrain": TerrainConfig(texel_m=texel, mesh_spacing_m=256.0, relief_m=1.0)})
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=1.0), duration_s=20.0)
    r = ScenarioRenderer(sc, effects=False)
    try:
        pos, C = camera_pose(truth, 10.0, r.camera)
        tiles = r.visible_tiles(pos, C)
        rng = np.random.default_rng(5)
        for t in tiles:
            t.texture = np.repeat(rng.integers(0, 256, t.texture.shape[:2], dtype=np.uint8)[..., None], 3, 2)
        rgb, depth = r.tiles.render(tiles, pos, C)
        fx = r.camera.K[0, 0]
    finally:
        r.close()
    assert (depth > 0).all()
    return rgb[..., 0].astype(np.float64), float(np.median(depth)) / fx / texel


def test_half_pixel_texels_are_filtered_as_square_pixels(white_frame):
    img, rho = white_frame
    assert 1.8 < rho < 2.3, rho
    box = band_ratio_dex(box_pixels(rho, 512, np.random.default_rng(1)))
    got = band_ratio_dex(img)
    assert abs(got - box) < 0.05, (got, box)
