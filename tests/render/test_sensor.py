"""The sensor model (oins.render.sensor, .motion): shot + read noise in electrons, auto exposure,
mono output, vignetting, motion blur along the image motion."""

import numpy as np
import pytest

from oins.render import motion, sensor
from oins.render.config import CameraConfig


def test_noise_variance_is_shot_plus_read_noise():
    """A flat field of mean N electrons: variance N + read^2 (in DN: gain^2 (N + r^2)); chi-square
    bounds on 200 x 200 x 3 samples (relative sigma of a variance estimate sqrt(2 / n) = 0.4 %)."""
    cfg = CameraConfig(read_noise_e=5.0, full_well_e=10000.0, gain_dn_per_e=0.0)
    rate = sensor.electrons_per_s(cfg)
    n_e = 2000.0
    L = np.full((200, 200, 3), 0.1, np.float32)
    T = n_e / (0.1 * rate)
    rng = np.random.default_rng(1)
    dn = sensor.expose(L, T, cfg, rng).astype(float)
    g = 255.0 / cfg.full_well_e
    assert dn.mean() == pytest.approx(g * n_e, rel=0.01)
    # rounding to DN adds 1/12 DN^2
    assert dn.var() == pytest.approx(g * g * (n_e + 25.0) + 1.0 / 12.0, rel=5 * np.sqrt(2.0 / dn.size) + 0.02)


def test_auto_exposure_puts_the_99th_percentile_at_the_target():
    cfg = CameraConfig()
    L = np.random.default_rng(2).uniform(0.02, 0.2, (100, 100, 3)).astype(np.float32)
    T = sensor.exposure_time_s(L, cfg)
    # the percentile of every other row and column (the module docstring)
    assert np.percentile(L[::2, ::2], 99) * sensor.electrons_per_s(cfg) * T == pytest.approx(0.7 * cfg.full_well_e, rel=1e-6)
    dark = np.full((10, 10, 3), 1e-7, np.float32)
    assert sensor.exposure_time_s(dark, cfg) == cfg.exposure_max_s


def test_mono_has_equal_channels_and_the_same_seed_the_same_image():
    cfg = CameraConfig(color="mono")
    L = np.random.default_rng(3).uniform(0.05, 0.2, (40, 50, 3)).astype(np.float32)
    a = sensor.expose(L, 1e-4, cfg, np.random.default_rng(7))
    b = sensor.expose(L, 1e-4, cfg, np.random.default_rng(7))
    assert np.array_equal(a, b)
    assert np.array_equal(a[..., 0], a[..., 1]) and np.array_equal(a[..., 1], a[..., 2])


def test_vignetting_is_cos4_share():
    rays = np.zeros((1, 2, 3))
    rays[..., 2] = 1.0
    rays[0, 1, 0] = np.tan(np.radians(30.0))
    v = sensor.vignetting_map(rays, 0.5)
    assert v[0, 0] == pytest.approx(1.0)
    assert v[0, 1] == pytest.approx(1.0 - 0.5 * (1.0 - np.cos(np.radians(30.0)) ** 4), rel=1e-6)


def test_motion_blur_spreads_a_line_along_the_motion():
    img = np.zeros((21, 41, 1), np.float32)
    img[:, 20] = 1.0
    d = np.zeros((21, 41, 2), np.float32)
    d[..., 0] = 6.0  # 6 px to the right during the exposure
    out = motion.motion_blur(img, d)
    row = out[10, :, 0]
    assert row.sum() == pytest.approx(1.0, rel=1e-5)
    assert np.count_nonzero(row > 1e-6) >= 6 and row.max() < 0.2
    # no blur across the motion
    d2 = np.zeros_like(d)
    d2[..., 1] = 6.0
    assert np.allclose(motion.motion_blur(img, d2), img)
