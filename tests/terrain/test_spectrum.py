"""Power-spectrum slope of images (oins.terrain.spectrum): known power laws, a real Landsat scene."""

from pathlib import Path

import numpy as np
import pytest

from oins.terrain.spectrum import power_law_image, radial_power_spectrum, spectral_slope

LANDSAT = Path(__file__).resolve().parents[1] / "data" / "landsat_rgb_crop256.tif"


@pytest.mark.parametrize("beta", [-1.5, -2.0, -3.0])
def test_slope_of_power_law_fields(beta):
    # 20 fields: the estimate's spread is about 0.05; the mean is within 0.1 of the truth
    rng = np.random.default_rng(11)
    s = [spectral_slope(power_law_image((128, 128), beta, rng)) for _ in range(20)]
    assert abs(np.mean(s) - beta) < 0.1 and np.std(s) < 0.12


def test_white_noise_is_flat_and_spectrum_has_the_variance():
    rng = np.random.default_rng(2)
    img = rng.normal(0.0, 10.0, (256, 256))
    assert abs(spectral_slope(img)) < 0.1
    # |FFT|^2 / sum(window^2) of white noise is its variance; a bin at k >= 0.15 averages >= ~150
    # independent coefficients (8 % spread), so 35 % is > 4 sigma per bin (P(fail) < 1e-3 for 16 bins)
    k, p = radial_power_spectrum(img, bins=16, k_lo=0.15, k_hi=0.45)
    assert np.allclose(p, 100.0, rtol=0.35) and abs(np.mean(p) - 100.0) < 6.0


def test_landsat_scene_falls_as_natural_images():
    import rasterio

    with rasterio.open(LANDSAT) as ds:
        a = np.moveaxis(ds.read([1, 2, 3]), 0, -1)
    s = [spectral_slope(a[r:r + 128, c:c + 128]) for r, c in ((0, 0), (0, 128), (128, 0), (128, 128), (64, 64))]
    assert all(-2.3 < x < -1.2 for x in s)
