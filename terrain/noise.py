"""Deterministic, non-repeating procedural noise on the plane (numpy, no global state).

Every value is a pure function of the coordinates (metres in the terrain plane, float64)
and an integer seed: the lattice is hashed with a 64-bit integer mix (splitmix64), so the
noise has no period (unlike the 256-entry permutation tables of classic Perlin noise,
which repeat every 256 cells and would give a matcher false correspondences). Each octave
is rotated by a different irrational angle and shifted, so lattice axes do not line up
across octaves (no axis-aligned artefacts).

Functions
---------
``gradient_noise(x, y, seed)``: gradient (Perlin-type) noise of unit lattice, about [-1, 1].
``fbm``: fractal Brownian motion (sum of octaves).
``ridged``: ridged multifractal (Musgrave), in [0, 1] roughly, sharp crests.
``warp``: domain warping (the coordinates displaced by two fBm fields).
``hash_uniform(ix, iy, seed)``: a uniform [0, 1) number per integer cell.
"""

from __future__ import annotations

import math

import numpy as np

_U = np.uint64
_P1 = _U(0x9E3779B97F4A7C15)
_P2 = _U(0xC2B2AE3D27D4EB4F)
_M1 = _U(0xBF58476D1CE4E5B9)
_M2 = _U(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = _U(30), _U(27), _U(31), _U(11)
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
#: 16 unit gradient directions, offset so that none is axis-aligned.
_N_GRAD = 16
_GRAD_ANGLES = (np.arange(_N_GRAD) + 0.5) * (2.0 * math.pi / _N_GRAD) + 0.1234
_GX = np.cos(_GRAD_ANGLES)
_GY = np.sin(_GRAD_ANGLES)


def _mix(h: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    h = h ^ (h >> _S30)
    h = h * _M1
    h = h ^ (h >> _S27)
    h = h * _M2
    return h ^ (h >> _S31)


def _seed_u64(seed: int) -> np.uint64:
    return _mix(np.array([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64))[0]


def hash_cells(ix, iy, seed: int) -> np.ndarray:
    """64-bit hash (uint64 array) of integer cells ``(ix, iy)`` (int64 arrays) and ``seed``."""
    with np.errstate(over="ignore"):
        a = np.asarray(ix, dtype=np.int64).astype(np.uint64)
        b = np.asarray(iy, dtype=np.int64).astype(np.uint64)
        return _mix((a * _P1) ^ _mix(b * _P2 ^ _seed_u64(seed)))


def hash_uniform(ix, iy, seed: int) -> np.ndarray:
    """Uniform [0, 1) float64 per integer cell (same shape as the broadcast of ix, iy)."""
    return (hash_cells(ix, iy, seed) >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


def gradient_noise(x, y, seed: int) -> np.ndarray:
    """Gradient noise with unit lattice spacing at points ``(x, y)`` (float64 arrays).

    Returns float64 of the broadcast shape, roughly in [-1, 1] (standard deviation about
    0.3), continuous with continuous first derivatives (quintic fade).
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    ix = x0.astype(np.int64)
    iy = y0.astype(np.int64)
    mask = _U(_N_GRAD - 1)
    if ix.size > 64:
        i_lo, i_hi = int(ix.min()), int(ix.max()) + 1
        j_lo, j_hi = int(iy.min()), int(iy.max()) + 1
        ni, nj = i_hi - i_lo + 1, j_hi - j_lo + 1
    else:
        ni = nj = 1 << 40
    if ni * nj <= ix.size:
        # regular inputs: hash each lattice node once, then gather (same values as hashing per point)
        li, lj = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1), indexing="ij")
        gl = (hash_cells(li, lj, seed) & mask).astype(np.intp).ravel()
        gxl, gyl = _GX[gl], _GY[gl]
        base = (ix - i_lo) * nj + (iy - j_lo)

        def corner(dx: int, dy: int) -> np.ndarray:
            k = base + (dx * nj + dy)
            return gxl[k] * (fx - dx) + gyl[k] * (fy - dy)
    else:
        def corner(dx: int, dy: int) -> np.ndarray:
            g = (hash_cells(ix + dx, iy + dy, seed) & mask).astype(np.intp)
            return _GX[g] * (fx - dx) + _GY[g] * (fy - dy)

    u = fx * fx * fx * (fx * (fx * 6.0 - 15.0) + 10.0)
    v = fy * fy * fy * (fy * (fy * 6.0 - 15.0) + 10.0)
    n00 = corner(0, 0)
    n10 = corner(1, 0)
    n01 = corner(0, 1)
    n11 = corner(1, 1)
    a = n00 + u * (n10 - n00)
    b = n01 + u * (n11 - n01)
    return 1.4142135623730951 * (a + v * (b - a))


def _octave_frame(seed: int, k: int):
    """Rotation (cos, sin) and offset of octave ``k`` (deterministic from the seed)."""
    ang = _GOLDEN_ANGLE * (k + 1) + 0.61803398875 * (seed % 97)
    off = hash_uniform(np.array([k]), np.array([seed]), 0x5EED)[0] * 1000.0 + 137.0 * k
    return math.cos(ang), math.sin(ang), off


def _octave_coords(x, y, wavelength_m: float, seed: int, k: int):
    c, s, off = _octave_frame(seed, k)
    inv = 1.0 / wavelength_m
    return (c * x - s * y) * inv + off, (s * x + c * y) * inv - off


def fbm(x, y, seed: int, wavelength_m: float, octaves: int = 5, lacunarity: float = 2.0, gain: float = 0.5):
    """Fractal Brownian motion: ``sum_k gain^k noise(x lacunarity^k / wavelength)``, normalised.

    Parameters
    ----------
    x, y : array_like, float64
        Plane coordinates, m.
    wavelength_m : float
        Wavelength of the first (largest) octave, m.

    Returns
    -------
    ndarray, float64, roughly in [-1, 1] (standard deviation about 0.3).
    """
    total = 0.0
    amp = 1.0
    norm = 0.0
    wl = wavelength_m
    for k in range(octaves):
        u, v = _octave_coords(x, y, wl, seed, k)
        total = total + amp * gradient_noise(u, v, seed + 7919 * k)
        norm += amp * amp
        amp *= gain
        wl /= lacunarity
    return total / math.sqrt(norm)


def ridged(x, y, seed: int, wavelength_m: float, octaves: int = 5, lacunarity: float = 2.0, gain: float = 0.5):
    """Ridged multifractal: ``(1 - |noise|)^2`` octaves, each weighted by the previous one.

    Sharp crest lines (mountain ridges) with smooth valleys. Returns float64 in [0, 1).
    """
    total = 0.0
    weight = 1.0
    amp = 1.0
    norm = 0.0
    wl = wavelength_m
    for k in range(octaves):
        u, v = _octave_coords(x, y, wl, seed ^ 0x51D6E, k)
        sig = (1.0 - np.abs(gradient_noise(u, v, seed + 104729 * (k + 1)))) ** 2
        sig = sig * weight
        weight = np.clip(sig * 2.0, 0.0, 1.0)
        total = total + amp * sig
        norm += amp
        amp *= gain
        wl /= lacunarity
    return total / norm


def warp(x, y, seed: int, wavelength_m: float, amplitude_m: float, octaves: int = 3):
    """Domain warping: ``(x + A fbm1(x, y), y + A fbm2(x, y))`` with two independent fBm fields, m."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    dx = fbm(x, y, seed + 1013, wavelength_m, octaves)
    dy = fbm(x, y, seed + 2027, wavelength_m, octaves)
    return x + amplitude_m * dx, y + amplitude_m * dy


def lattice_noise_tile(x0: float, y_top: float, n: int, texel_m: float, seed: int, wavelength_m: float,
                       angle_rad: float = 0.0, stretch: float = 1.0) -> np.ndarray:
    """Value noise (hashed lattice, bicubic) on a tile's texel grid, fast (``cv2.warpAffine``).

    Texel ``(r, c)`` is centred at plane ``x = x0 + (c + 0.5) texel_m``,
    ``y = y_top - (r + 0.5) texel_m``. The lattice has spacing ``wavelength_m`` along the
    direction ``angle_rad`` (from east, counter-clockwise) and ``stretch * wavelength_m``
    across it (``stretch > 1``: streaks along ``angle_rad + 90 deg``); its nodes are hashed
    from their integer indices, so the field is continuous across tiles and depends only on
    the plane coordinates and the seed (resampling rounds texel positions to 1/32 of a
    lattice cell).

    Returns (n, n) float32, about [-1, 1] (standard deviation about 0.45).
    """
    import cv2

    ca, sa = math.cos(angle_rad), math.sin(angle_rad)
    lu, lv = float(wavelength_m), float(wavelength_m) * float(stretch)
    xc, yc = x0 + 0.5 * texel_m, y_top - 0.5 * texel_m  # centre of texel (0, 0)
    # lattice coordinates (u, v) of texel (r, c): affine in (c, r)
    u0, uc, ur = (ca * xc + sa * yc) / lu, ca * texel_m / lu, -sa * texel_m / lu
    v0, vc, vr = (-sa * xc + ca * yc) / lv, -sa * texel_m / lv, -ca * texel_m / lv
    cu = [u0, u0 + uc * (n - 1), u0 + ur * (n - 1), u0 + (uc + ur) * (n - 1)]
    cv_ = [v0, v0 + vc * (n - 1), v0 + vr * (n - 1), v0 + (vc + vr) * (n - 1)]
    i_lo, i_hi = int(math.floor(min(cu))) - 2, int(math.floor(max(cu))) + 3
    j_lo, j_hi = int(math.floor(min(cv_))) - 2, int(math.floor(max(cv_))) + 3
    ii, jj = np.meshgrid(np.arange(i_lo, i_hi + 1), np.arange(j_lo, j_hi + 1))  # rows j, columns i
    lattice = (2.0 * hash_uniform(ii, jj, seed) - 1.0).astype(np.float32)
    M = np.array([[uc, ur, u0 - i_lo], [vc, vr, v0 - j_lo]], dtype=np.float64)
    return cv2.warpAffine(lattice, M, (n, n), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def pink_noise_tile(x0: float, y_top: float, n: int, texel_m: float, seed: int, longest_m: float,
                    shortest_m: float, gain: float = 0.9, stretch: float = 1.0,
                    angle_rad: float | None = None) -> np.ndarray:
    """Sum of :func:`lattice_noise_tile` octaves from ``longest_m`` down to ``shortest_m`` (halving).

    Octave ``k`` has amplitude ``gain^k``; its radially averaged power then falls as
    ``k^(-2 - 2 log2(1 / gain))`` (``gain = 1``: ``k^-2``, the spectrum of natural images;
    ``0.5``: ``k^-4``, smooth fBm). Each octave is rotated by the golden angle (no lattice
    axes line up), unless ``angle_rad`` fixes one direction for all (with ``stretch``: wind
    streaks). Returns (n, n) float32, normalised to a standard deviation of about 0.45.
    """
    total = np.zeros((n, n), dtype=np.float32)
    norm = 0.0
    amp = 1.0
    wl = float(longest_m)
    k = 0
    while wl >= shortest_m * (1.0 - 1e-9) or k == 0:
        ang = (_GOLDEN_ANGLE * (k + 1) + 0.61803398875 * (seed % 97)) if angle_rad is None else angle_rad
        total += np.float32(amp) * lattice_noise_tile(x0, y_top, n, texel_m, seed + 7919 * k, wl, ang, stretch)
        norm += amp * amp
        amp *= gain
        wl *= 0.5
        k += 1
    return total / np.float32(math.sqrt(norm))
