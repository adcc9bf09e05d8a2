"""The camera's sensor: lens vignetting, exposure, photon (shot) and read noise in electrons,
8-bit quantization, mono or colour.

Radiance comes in relative units (albedo x irradiance relative to the solar constant in
400..700 nm, :data:`oins.render.sun.SOLAR_VISIBLE_W_M2`). A pixel collects

    N_e = L E0 / (4 F^2) * A_pix * t * QE * lambda / (h c)     electrons  (lambda = 550 nm)

(radiance ``L E0 / pi`` through an f/F lens, focal-plane irradiance ``pi L / (4 F^2)``). The
exposure ``t`` is ``[camera] exposure_s``, or automatic: the 99th percentile of the frame at
``exposure_target`` of the full well, at most ``exposure_max_s`` (the percentile of every
other row and column). Noise: photon noise plus Gaussian read noise (``read_noise_e``): exact
Poisson draws (``rng.poisson``) where the mean is below :data:`POISSON_BELOW_E` electrons, the
Gaussian of variance ``N + read^2`` above it (EMVA 1288's linear model; the Poisson law's skew is
below 0.1 there), clipped to ``[0, full_well_e]``,
converted at ``gain_dn_per_e`` (default ``255 / full_well_e``) and rounded to 8 bits. Colour:
the three channels are sampled independently (a demosaiced sensor's noise is correlated: not
modelled); mono: Rec. 601 luminance, one draw, three equal channels. Vignetting: a share
``vignetting`` of the natural ``cos^4`` falloff of a pinhole lens.
"""

from __future__ import annotations

import numpy as np

from oins.render.sun import SOLAR_VISIBLE_W_M2

PLANCK_J_S = 6.62607015e-34
LIGHT_SPEED_M_S = 299792458.0
WAVELENGTH_M = 550e-9
LUMA_601 = np.array([0.299, 0.587, 0.114], np.float32)
#: Mean signal (electrons) below which the photon noise is drawn from the exact Poisson law.
POISSON_BELOW_E = 100.0


def electrons_per_s(cfg) -> float:
    """Electrons per second per pixel for unit relative radiance (``[camera]`` ``cfg``)."""
    area = (cfg.pixel_pitch_um * 1e-6) ** 2
    return (SOLAR_VISIBLE_W_M2 / (4.0 * cfg.f_number ** 2) * area * cfg.quantum_efficiency
            * WAVELENGTH_M / (PLANCK_J_S * LIGHT_SPEED_M_S))


def vignetting_map(rays_c: np.ndarray, share: float) -> np.ndarray:
    """(H, W) relative illumination ``1 - share (1 - cos^4 theta)`` of pixel rays (H, W, 3), z = 1."""
    cos2 = 1.0 / np.sum(rays_c * rays_c, axis=2)
    return (1.0 - share * (1.0 - cos2 * cos2)).astype(np.float32)


def exposure_time_s(radiance: np.ndarray, cfg) -> float:
    """The exposure, s: ``cfg.exposure_s``, or automatic (see the module docstring)."""
    if cfg.exposure_s > 0:
        return float(cfg.exposure_s)
    rate = float(np.percentile(radiance[::2, ::2], 99.0)) * electrons_per_s(cfg)
    if not rate > 0:
        return float(cfg.exposure_max_s)
    return float(min(cfg.exposure_target * cfg.full_well_e / rate, cfg.exposure_max_s))


def expose(radiance: np.ndarray, exposure_s: float, cfg, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 image of a radiance image (H, W, 3) float exposed for ``exposure_s``."""
    if cfg.color == "mono":
        radiance = (radiance @ LUMA_601)[..., None]
    mean_e = np.maximum(radiance * np.float32(electrons_per_s(cfg) * exposure_s), np.float32(0.0))
    mean_e = np.minimum(mean_e, np.float32(1e9))
    read2 = np.float32(cfg.read_noise_e ** 2)
    e = mean_e + np.sqrt(mean_e + read2) * rng.standard_normal(mean_e.shape, dtype=np.float32)
    low = mean_e < POISSON_BELOW_E
    if low.any():
        e_low = rng.poisson(mean_e[low]).astype(np.float32)
        if cfg.read_noise_e > 0:
            e_low += rng.normal(0.0, cfg.read_noise_e, e_low.shape).astype(np.float32)
        e[low] = e_low
    e = np.clip(e, 0.0, cfg.full_well_e)
    gain = cfg.gain_dn_per_e if cfg.gain_dn_per_e > 0 else 255.0 / cfg.full_well_e
    dn = np.clip(np.rint(e * gain), 0, 255).astype(np.uint8)
    if dn.shape[2] == 1:
        dn = np.repeat(dn, 3, axis=2)
    return np.ascontiguousarray(dn)
