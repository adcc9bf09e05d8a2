"""The aircraft's onboard height map: the terrain resampled coarser, with its own height error.

This is what the estimator knows of the ground (a map database such as SRTM or a DTED
level, loaded before the flight), not the rendering mesh: heights on a regular grid of the
terrain plane at ``spacing_m`` (default 90 m, SRTM-3 like), each node = the terrain's
analytic height + a spatially correlated error (value noise of standard deviation about
``error_sigma_m`` and correlation length ``error_correlation_m``, fixed by ``seed``), read back
by bilinear interpolation. The error is drawn by the simulator; the estimator only knows
the map's datasheet sigma (``[filter] map_sigma_m``).

``[height_map]`` keys (all optional)::

    [height_map]
    spacing_m = 90.0              # grid spacing of the map
    error_sigma_m = 5.0           # simulated map height error, 1 sigma (SRTM: about 5-10 m)
    error_correlation_m = 2000.0  # its correlation length
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from pydantic import Field

from oins.schema_types import Section

#: Grid nodes per side of one cached block.
BLOCK = 64


class HeightMapConfig(Section):
    """``[height_map]``: the onboard map the simulator gives the aircraft."""

    spacing_m: float = Field(default=90.0, gt=1.0, le=5000.0)
    error_sigma_m: float = Field(default=5.0, ge=0.0, le=1000.0)
    error_correlation_m: float = Field(default=2000.0, gt=0.0, le=1e6)


def _hash_normal(i: np.ndarray, j: np.ndarray, seed: int) -> np.ndarray:
    """Standard normal values (same shape) fixed by integer lattice coordinates and a seed
    (splitmix64 hashes, Box-Muller): independent of the order in which nodes are asked for."""
    def mix(x):
        x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
        x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
        x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
        return x ^ (x >> np.uint64(31))

    with np.errstate(over="ignore"):
        base = mix(np.uint64(seed) * np.ones_like(i, dtype=np.uint64))
        k = mix(base ^ mix(i.astype(np.int64).view(np.uint64) ^ mix(j.astype(np.int64).view(np.uint64))))
        k2 = mix(k)
    u1 = ((k >> np.uint64(11)).astype(np.float64) + 0.5) / 2.0**53
    u2 = ((k2 >> np.uint64(11)).astype(np.float64) + 0.5) / 2.0**53
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


class OnboardHeightMap:
    """Gridded map heights of a :class:`oins.terrain.tiles.TerrainModel`, with an error field.

    ``height_m(lat_rad, lon_rad)`` (arrays, m above the ellipsoid) and ``slope(lat, lon)``
    ((dh/dE, dh/dN), dimensionless) are what the estimator calls.
    """

    def __init__(self, terrain, config: HeightMapConfig | None = None, seed: int = 0, max_blocks: int = 256):
        self.terrain = terrain
        self.config = config or HeightMapConfig()
        self.seed = int(seed)
        self._blocks: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._max_blocks = int(max_blocks)

    @classmethod
    def for_terrain(cls, terrain, config: HeightMapConfig | None = None) -> "OnboardHeightMap":
        """The map of ``terrain``: its error field fixed by the terrain seed (the same database
        for every flight over it)."""
        import zlib

        return cls(terrain, config, seed=zlib.crc32(f"height_map/{terrain.seed}".encode()))

    @property
    def spacing_m(self) -> float:
        return self.config.spacing_m

    def error_m(self, x_m, y_m) -> np.ndarray:
        """The map's height error at plane points (value noise on the correlation lattice), m."""
        c = self.config
        if c.error_sigma_m == 0.0:
            return np.zeros(np.shape(x_m))
        gx, gy = np.asarray(x_m) / c.error_correlation_m, np.asarray(y_m) / c.error_correlation_m
        i0, j0 = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
        a, b = gx - i0, gy - j0
        a, b = a * a * (3 - 2 * a), b * b * (3 - 2 * b)  # smoothstep: C1 field
        n = lambda di, dj: _hash_normal(i0 + di, j0 + dj, self.seed)  # noqa: E731
        v = (1 - a) * (1 - b) * n(0, 0) + a * (1 - b) * n(1, 0) + (1 - a) * b * n(0, 1) + a * b * n(1, 1)
        # bilinear blending of independent unit normals has variance (1-a)^2.. summed: renormalize
        var = ((1 - a) ** 2 + a**2) * ((1 - b) ** 2 + b**2)
        return c.error_sigma_m * v / np.sqrt(var)

    def _block(self, bi: int, bj: int) -> np.ndarray:
        key = (bi, bj)
        blk = self._blocks.get(key)
        if blk is None:
            s = self.spacing_m
            ii, jj = np.meshgrid(np.arange(BLOCK + 1) + bi * BLOCK, np.arange(BLOCK + 1) + bj * BLOCK, indexing="ij")
            x, y = ii * s, jj * s
            blk = self.terrain.height_m(x, y) + self.error_m(x, y)
            self._blocks[key] = blk
            if len(self._blocks) > self._max_blocks:
                self._blocks.popitem(last=False)
        else:
            self._blocks.move_to_end(key)
        return blk

    def node_heights(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Map heights at integer grid nodes (i, j) (node (i, j) is at plane (i s, j s))."""
        i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
        out = np.empty(i.shape)
        bi, bj = np.floor_divide(i, BLOCK), np.floor_divide(j, BLOCK)
        for key in set(zip(bi.ravel().tolist(), bj.ravel().tolist())):
            sel = (bi == key[0]) & (bj == key[1])
            out[sel] = self._block(*key)[i[sel] - key[0] * BLOCK, j[sel] - key[1] * BLOCK]
        return out

    def height_plane_m(self, x_m, y_m) -> np.ndarray:
        """Bilinear map height at plane points, m."""
        s = self.spacing_m
        gx, gy = np.asarray(x_m, float) / s, np.asarray(y_m, float) / s
        i0, j0 = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
        a, b = gx - i0, gy - j0
        h = self.node_heights
        return ((1 - a) * (1 - b) * h(i0, j0) + a * (1 - b) * h(i0 + 1, j0)
                + (1 - a) * b * h(i0, j0 + 1) + a * b * h(i0 + 1, j0 + 1))

    def height_m(self, lat_rad, lon_rad) -> np.ndarray:
        """Map height (m above the ellipsoid) at geodetic points (arrays, rad)."""
        x, y = self.terrain.geodetic_to_plane(np.atleast_1d(lat_rad), np.atleast_1d(lon_rad))
        return self.height_plane_m(x, y)

    def slope(self, lat_rad, lon_rad) -> tuple[np.ndarray, np.ndarray]:
        """(dh/dE, dh/dN) of the map at geodetic points (central differences over one spacing)."""
        x, y = self.terrain.geodetic_to_plane(np.atleast_1d(lat_rad), np.atleast_1d(lon_rad))
        d = 0.5 * self.spacing_m
        sE = (self.height_plane_m(x + d, y) - self.height_plane_m(x - d, y)) / (2 * d)
        sN = (self.height_plane_m(x, y + d) - self.height_plane_m(x, y - d)) / (2 * d)
        return sE, sN

    def points_within(self, lat_rad: float, lon_rad: float, radius_m: float):
        """Grid nodes within ``radius_m`` of a point: plane (x, y) (K,) each and heights (K,)."""
        x0, y0 = self.terrain.geodetic_to_plane(np.array([lat_rad]), np.array([lon_rad]))
        s = self.spacing_m
        r = int(np.ceil(radius_m / s))
        ci, cj = int(np.floor(x0[0] / s)), int(np.floor(y0[0] / s))
        ii, jj = np.meshgrid(np.arange(ci - r, ci + r + 2), np.arange(cj - r, cj + r + 2), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        keep = np.hypot(ii * s - x0[0], jj * s - y0[0]) <= radius_m + s
        ii, jj = ii[keep], jj[keep]
        return ii * s, jj * s, self.node_heights(ii, jj)


__all__ = ["HeightMapConfig", "OnboardHeightMap"]
