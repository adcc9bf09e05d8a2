"""Aerial perspective: the air between the ground and the camera dims the ground and adds a veil.

Per pixel, for the path from the ground point (height ``h_g``) to the camera (``h_c``), range
``r``: optical depth of an exponential layer of scale height ``H`` and sea-level extinction ``b0``,
``tau = b0 r H (exp(-h_g / H) - exp(-h_c / H)) / (h_c - h_g)`` (``b0 r exp(-h / H)`` for a level
path), for aerosol (``H`` = 1.2 km, ``b0 = 3.912 / V - b_Rayleigh(550 nm)``, Koschmieder's
visibility ``V``) plus Rayleigh scattering (``H`` = 8 km, per colour channel). The observed
radiance is ``L T + A E_h (1 - T)``, ``T = exp(-tau)``: the airlight of an optically thick path
is taken as the radiance of a Lambertian reflector of albedo :data:`AIRLIGHT_ALBEDO` under the
frame's flat-ground irradiance ``E_h``. Pixels with no terrain (depth 0) are left as they are.
``T`` is computed on every 4th pixel and interpolated (it varies over hundreds of pixels).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Rayleigh extinction at sea level, 1/m, for the R, G, B channels (about 610, 550, 465 nm).
RAYLEIGH_B0_PER_M = np.array([7.0e-6, 11.6e-6, 22.0e-6])
RAYLEIGH_SCALE_HEIGHT_M = 8000.0
AEROSOL_SCALE_HEIGHT_M = 1200.0
#: Radiance of an optically thick path of air, as the albedo of a sunlit Lambertian surface.
AIRLIGHT_ALBEDO = np.array([0.62, 0.68, 0.78])


def _layer_depth(b0, H, r, h_g, h_c):
    dh = h_c - h_g
    level = np.abs(dh) < 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        slant = H * (np.exp(-h_g / H) - np.exp(-h_c / H)) / np.where(level, 1.0, dh)
    return b0 * r * np.where(level, np.exp(-0.5 * (h_g + h_c) / H), slant)


def transmittance(range_m: np.ndarray, h_ground_m: np.ndarray, h_cam_m: float, visibility_m: float) -> np.ndarray:
    """(H, W, 3) transmittance of the air along each pixel's path (range and heights in m)."""
    b_aer = max(3.912 / visibility_m - RAYLEIGH_B0_PER_M[1], 0.0)
    tau_a = _layer_depth(b_aer, AEROSOL_SCALE_HEIGHT_M, range_m, h_ground_m, h_cam_m)
    out = np.empty(range_m.shape + (3,), np.float32)
    for c in range(3):
        tau = tau_a + _layer_depth(RAYLEIGH_B0_PER_M[c], RAYLEIGH_SCALE_HEIGHT_M, range_m, h_ground_m, h_cam_m)
        out[..., c] = np.exp(-tau)
    return out


def apply_haze(radiance: np.ndarray, depth_m: np.ndarray, rays_c: np.ndarray, up_c: np.ndarray, h_cam_m: float,
               E_h: float, visibility_m: float) -> np.ndarray:
    """Radiance (H, W, 3) float32 seen through the air.

    Parameters
    ----------
    radiance : (H, W, 3) float32, ground radiance (albedo x irradiance, relative units)
    depth_m : (H, W) z_c depth, m (0 = no terrain)
    rays_c : (H, W, 3) pixel rays in the camera frame with z = 1
    up_c : (3,) local up at the camera, camera frame
    h_cam_m : camera height, m
    E_h : flat-ground irradiance of the frame (relative), scales the airlight
    visibility_m : meteorological visibility, m
    """
    # the transmittance varies slowly over the image: computed on every 4th pixel, interpolated
    step = 4
    Hh, Ww = depth_m.shape
    d_s = depth_m[::step, ::step].astype(np.float64)
    r_s = rays_c[::step, ::step]
    r = d_s * np.linalg.norm(r_s, axis=2)
    h_g = h_cam_m + d_s * (r_s @ up_c)
    T = cv2.resize(transmittance(r, h_g, h_cam_m, visibility_m), (Ww, Hh), interpolation=cv2.INTER_LINEAR)
    A = (AIRLIGHT_ALBEDO * E_h).astype(np.float32)
    out = radiance - A  # L T + A (1 - T) = (L - A) T + A
    out *= T
    out += A
    miss = depth_m <= 0
    if miss.any():
        out[miss] = radiance[miss]
    return out
