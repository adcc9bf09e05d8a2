"""Procedural heightfield on the terrain plane: warped fBm hills, ridged mountains, lakes, river valleys.

The height is a pure function of the plane coordinates ``(x, y)`` (metres, float64, see
:mod:`oins.terrain.tiles` for the plane <-> geodetic mapping) and the seed, so tiles
built independently agree exactly on their shared edges, and a tile depends only on the
seed and its index. Heights are metres above the ellipsoid (no geoid).

Model::

    (xw, yw) = warp(x, y)                                  domain warping, 1.5 km
    r        = (0.55 (0.5 + 0.5 fbm(xw, yw)) + 0.45 ridged(xw, yw))^1.5     in [0, 1]
    lake     = fbm_lake(x, y) < q(lake_fraction)          flat water at base height
    river    = |fbm_river| / |grad fbm_river| < w / 2      zero-contours: meandering lines
    h        = base + relief * r * s_lake * s_river         s_* -> 0 at the shore, 1 inland

Forced water (``[[terrain.cover]]``, :mod:`oins.terrain.cover`) is a lake over its box and the
natural margin round it (:meth:`oins.terrain.cover.ForcedCover.cover_m`), with ``s`` rising from 0
at its shore to 1 at :data:`oins.terrain.cover.SHORE_M` beyond (:func:`smootherstep`: no crease).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri

from oins.terrain import noise
from oins.terrain.config import TerrainConfig

#: Empirical standard deviation of :func:`oins.terrain.noise.fbm` (used to turn area fractions into thresholds).
FBM_STD = 0.29
_LAKE_WAVELENGTH_M = 7000.0
_RIVER_WAVELENGTH_M = 12000.0
_RIVER_VALLEY_M = 350.0
_SHORE_BAND = 0.10


def fraction_threshold(fraction: float) -> float:
    """fBm threshold below which about ``fraction`` of the plane lies (+-inf at 1 and 0)."""
    if fraction <= 0.0:
        return -math.inf
    if fraction >= 1.0:
        return math.inf
    return float(ndtri(fraction)) * FBM_STD


def smoothstep(e0, e1, x):
    """Hermite step from 0 at ``e0`` to 1 at ``e1`` (arrays)."""
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def smootherstep(e0, e1, x):
    """Quintic step from 0 at ``e0`` to 1 at ``e1`` (arrays), with no jump of curvature at its ends:
    a slope that starts there shows no crease (interpolated on the mesh, a curvature jump along
    a line across the grid shades as a row of teeth one mesh cell apart)."""
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


class ProceduralHeightfield:
    """Heights and water of the procedural terrain.

    Parameters
    ----------
    seed : int
        Terrain seed.
    config : TerrainConfig
        ``relief_m``, ``base_height_m``, ``lake_fraction``, ``river_width_m`` are used.
    """

    def __init__(self, seed: int, config: TerrainConfig, water: bool = True, cover=None):
        self.seed = int(seed)
        self.config = config
        self.water = water
        #: :class:`oins.terrain.cover.ForcedCover` or None
        self.cover = cover
        self._lake_thr = fraction_threshold(config.lake_fraction) if water else -math.inf
        self._river_half_m = 0.5 * config.river_width_m if water else 0.0

    # -- components ---------------------------------------------------------------------
    def relief(self, x, y) -> np.ndarray:
        """Unit relief r in [0, 1] at plane points (float64 arrays, m)."""
        s = self.seed
        xw, yw = noise.warp(x, y, s + 11, 6000.0, 1500.0, octaves=3)
        hills = 0.5 + 0.5 * noise.fbm(xw, yw, s + 23, 9000.0, octaves=6)
        ridges = noise.ridged(xw, yw, s + 37, 6000.0, octaves=5)
        r = np.clip(0.55 * hills + 0.45 * ridges, 0.0, 1.0)
        return r**1.5

    def lake_value(self, x, y) -> np.ndarray:
        """Lake field (fBm); water where it is below the lake threshold."""
        xw, yw = noise.warp(x, y, self.seed + 41, 3000.0, 800.0, octaves=2)
        return noise.fbm(xw, yw, self.seed + 43, _LAKE_WAVELENGTH_M, octaves=4)

    def river_distance_m(self, x, y) -> np.ndarray:
        """Signed distance to the nearest river centre line, m (first order: f / |grad f|; smooth, so
        it can be interpolated; its absolute value is the distance)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        eps = 2.0

        def f(a, b):
            aw, bw = noise.warp(a, b, self.seed + 53, 2500.0, 600.0, octaves=2)
            return noise.fbm(aw, bw, self.seed + 59, _RIVER_WAVELENGTH_M, octaves=3)

        f0 = f(x, y)
        gx = (f(x + eps, y) - f0) / eps
        gy = (f(x, y + eps) - f0) / eps
        return f0 / np.maximum(np.hypot(gx, gy), 1e-9)

    # -- the model ------------------------------------------------------------------------
    def evaluate(self, x, y) -> dict[str, np.ndarray]:
        """All fields at plane points.

        Returns a dict of arrays: ``h_m`` (height), ``water``, ``lake``, ``river`` (bool),
        ``relief`` (unit relief), ``lake_v`` (lake field minus its threshold: water below 0),
        ``river_d`` (signed river distance, m; +inf without rivers).
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        cfg = self.config
        r = self.relief(x, y) if cfg.relief_m > 0 else np.zeros(np.broadcast(x, y).shape)
        s = np.ones_like(r)
        lake = np.zeros(r.shape, dtype=bool)
        river = np.zeros(r.shape, dtype=bool)
        lake_v = np.full(r.shape, np.inf)
        river_d = np.full(r.shape, np.inf)
        if self._lake_thr > -math.inf:
            if self._lake_thr == math.inf:
                lake[...] = True
                s[...] = 0.0
                lake_v[...] = -np.inf
            else:
                lv = self.lake_value(x, y)
                lake = lv < self._lake_thr
                lake_v = lv - self._lake_thr
                s = s * smoothstep(self._lake_thr, self._lake_thr + _SHORE_BAND, lv)
        if self._river_half_m > 0:
            river_d = self.river_distance_m(x, y)
            d = np.abs(river_d)
            river = d < self._river_half_m
            s = s * smoothstep(self._river_half_m, self._river_half_m + _RIVER_VALLEY_M, d)
        if self.cover is not None:
            from oins.terrain.cover import SHORE_M

            d = self.cover.cover_m(x, y, "water")
            lake = lake | (d > 0)
            lake_v = np.minimum(lake_v, -d)
            s = s * smootherstep(0.0, SHORE_M, -d)
        h = cfg.base_height_m + cfg.relief_m * r * s
        return {"h_m": h, "water": lake | river, "lake": lake, "river": river, "relief": r,
                "lake_v": lake_v, "river_d": river_d}

    def height_m(self, x, y) -> np.ndarray:
        """Height above the ellipsoid, m, at plane points (float64 arrays)."""
        return self.evaluate(x, y)["h_m"]
