"""Image statistics of the terrain's realism: the radially averaged power spectrum and its slope.

Natural aerial and satellite images have a power spectrum that falls as a power of the
spatial frequency, ``P(k) ~ k^beta`` with ``beta`` about -2 (scale invariance, Field 1987;
van der Schaaf & van Hateren 1996); an image without fine texture falls faster (-3 and
below). :func:`spectral_slope` measures ``beta`` of a grey image:

1. the mean is removed and a 2-D Hann window applied (no leakage from the image edges);
2. ``P = |FFT|^2`` is averaged over annuli of radius ``k = hypot(kx, ky)`` (cycles/pixel),
   in logarithmically spaced bins;
3. ``log10 P`` is fitted by a straight line of ``log10 k`` over ``k_lo .. k_hi`` (default
   4 cycles per window .. 0.35 cycles/px: below the Nyquist band, which the renderer's
   texture filtering and the sensor's pixels shape, and above the few lowest bins, which
   the window spoils).
"""

from __future__ import annotations

import numpy as np

from oins.errors import ValidationError

#: Default upper end of the fitted band, cycles/pixel.
K_HI = 0.35
#: Default lower end of the fitted band, cycles per window side.
K_LO_CYCLES = 4.0


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) float64 grey image (ITU-R BT.601 luma of an (H, W, 3) RGB image, or the image itself)."""
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 3:
        return a[..., 0] * 0.299 + a[..., 1] * 0.587 + a[..., 2] * 0.114
    if a.ndim != 2:
        raise ValidationError("image", "an (H, W) or (H, W, 3) array", a.shape)
    return a


def radial_power_spectrum(image: np.ndarray, bins: int = 24, k_lo: float | None = None, k_hi: float = 0.5):
    """Radially averaged power spectrum of an image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array (RGB is turned grey)
    bins : number of logarithmically spaced frequency bins between ``k_lo`` and ``k_hi``
    k_lo, k_hi : band, cycles/pixel (``k_lo`` default: 1 cycle per window side)

    Returns
    -------
    k : (B,) bin centres (geometric mean of the frequencies in the bin), cycles/pixel
    power : (B,) mean ``|FFT|^2`` of the windowed, mean-free image in the bin (grey levels^2)
    (empty bins are left out, so B <= bins)
    """
    g = to_gray(image)
    H, W = g.shape
    if min(H, W) < 16:
        raise ValidationError("image", "at least 16 x 16 pixels", g.shape)
    g = g - g.mean()
    win = np.outer(np.hanning(H), np.hanning(W))
    P = np.abs(np.fft.fft2(g * win)) ** 2 / float((win**2).sum())
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(H), np.fft.fftfreq(W), indexing="ij"))
    lo = 1.0 / min(H, W) if k_lo is None else float(k_lo)
    edges = np.geomspace(lo, k_hi, bins + 1)
    idx = np.digitize(k.ravel(), edges) - 1
    ok = (idx >= 0) & (idx < bins)
    cnt = np.bincount(idx[ok], minlength=bins)
    psum = np.bincount(idx[ok], weights=P.ravel()[ok], minlength=bins)
    lks = np.bincount(idx[ok], weights=np.log(k.ravel()[ok]), minlength=bins)
    keep = cnt > 0
    return np.exp(lks[keep] / cnt[keep]), psum[keep] / cnt[keep]


def spectral_slope(image: np.ndarray, k_lo: float | None = None, k_hi: float = K_HI) -> float:
    """Slope ``beta`` of ``log10 P`` against ``log10 k`` (``P ~ k^beta``) of an image.

    ``k_lo`` default: :data:`K_LO_CYCLES` cycles per window side. Returns NaN for a flat image.
    """
    g = to_gray(image)
    lo = K_LO_CYCLES / min(g.shape) if k_lo is None else float(k_lo)
    if not lo < k_hi:
        raise ValidationError("k_lo", f"below k_hi = {k_hi}", lo)
    k, p = radial_power_spectrum(g, bins=16, k_lo=lo, k_hi=k_hi)
    good = p > 0
    if good.sum() < 3:
        return float("nan")
    return float(np.polyfit(np.log10(k[good]), np.log10(p[good]), 1)[0])


def power_law_image(shape_hw: tuple[int, int], beta: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) float64 Gaussian random field whose power spectrum is ``k^beta`` (a test signal)."""
    H, W = shape_hw
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(H), np.fft.fftfreq(W), indexing="ij"))
    k[0, 0] = 1.0
    amp = k ** (0.5 * beta)
    amp[0, 0] = 0.0
    spec = amp * (rng.standard_normal((H, W)) + 1j * rng.standard_normal((H, W)))
    return np.real(np.fft.ifft2(spec))
