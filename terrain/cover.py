"""Land cover forced over parts of the procedural terrain (``[[terrain.cover]]``).

A region is a latitude/longitude box whose ground is made water (a flat lake at
``base_height_m``, with a shore over :data:`SHORE_M`) or forest (no villages, fields or
roads inside). It is how a scenario puts a stretch of feature-poor ground under the route
(the camera's weak case: water and forest give Harris almost no corners)::

    [[terrain.cover]]
    kind = "water"               # or "forest"
    lat_min_deg = 45.10          # the box, degrees on the route's ellipsoid
    lat_max_deg = 45.18
    lon_min_deg = 45.08
    lon_max_deg = 45.20

The box's corners are mapped into the terrain plane once (:class:`ForcedCover`). The ground the
cover takes is the box with a natural, hash-seeded outline (:meth:`ForcedCover.cover_m`): the
corners rounded to :data:`CORNER_M`, the edges wandering up to :data:`OUTLINE_M` in and out with
an fBm of :data:`OUTLINE_WAVELENGTH_M`, so a lake or a forest has a shore, not a ruled edge with
square corners. The fields of :mod:`oins.terrain.heightfield` and :mod:`oins.terrain.landcover`
are overridden by that signed field (positive inside, m), so the cover is a pure function of the
plane point and the seed like the rest of the terrain.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from oins.schema_types import Section
from oins.terrain import noise

#: Width of the shore around forced water: the relief rises from the water level over it, m (wide
#: enough for the 32 m mesh: over 300 m, a rise of a few hundred metres was a cliff that the mesh's
#: interpolation drew with teeth one cell apart).
SHORE_M = 800.0
#: The natural outline: the box with its corners rounded to CORNER_M (at most a quarter of its
#: shortest edge), wandering up to OUTLINE_M in
#: and out of it (an fBm of OUTLINE_WAVELENGTH_M, 5 octaves: bays and points down to ~150 m), m.
CORNER_M = 250.0
OUTLINE_M = 120.0
OUTLINE_WAVELENGTH_M = 2400.0


class CoverRegion(Section):
    """One ``[[terrain.cover]]`` region: ``kind`` over a latitude/longitude box (degrees)."""

    kind: Literal["water", "forest"]
    lat_min_deg: float = Field(ge=-89.0, le=89.0)
    lat_max_deg: float = Field(ge=-89.0, le=89.0)
    lon_min_deg: float = Field(ge=-180.0, le=180.0)
    lon_max_deg: float = Field(ge=-180.0, le=180.0)

    @model_validator(mode="after")
    def _box(self):
        if not self.lat_min_deg < self.lat_max_deg:
            raise ValueError(f"lat_min_deg ({self.lat_min_deg}) must be below lat_max_deg ({self.lat_max_deg})")
        if not self.lon_min_deg < self.lon_max_deg:
            raise ValueError(f"lon_min_deg ({self.lon_min_deg}) must be below lon_max_deg ({self.lon_max_deg})")
        if self.lat_max_deg - self.lat_min_deg > 5.0 or self.lon_max_deg - self.lon_min_deg > 5.0:
            raise ValueError("a cover box may span at most 5 deg (the terrain plane is a local projection)")
        return self


class ForcedCover:
    """The regions in the terrain plane: convex quadrilaterals (corners from ``to_plane``) and their
    natural outlines (drawn from ``seed``, the terrain's).

    Parameters
    ----------
    regions : sequence of :class:`CoverRegion`
    to_plane : ``(lat_rad (K,), lon_rad (K,)) -> (x_m (K,), y_m (K,))``, the terrain projection
    seed : int, the terrain seed
    """

    def __init__(self, regions, to_plane, seed: int = 0):
        self.kinds = [r.kind for r in regions]
        self.seed = int(seed)
        self.quads = []
        for r in regions:
            lat = np.radians([r.lat_min_deg, r.lat_min_deg, r.lat_max_deg, r.lat_max_deg])
            lon = np.radians([r.lon_min_deg, r.lon_max_deg, r.lon_max_deg, r.lon_min_deg])
            x, y = to_plane(lat, lon)
            self.quads.append(np.column_stack([x, y]))  # counter-clockwise: SW, SE, NE, NW

    def __bool__(self) -> bool:
        return bool(self.quads)

    @staticmethod
    def _box_m(q: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Exact signed distance (m) into the convex quadrilateral ``q`` (4, 2): positive inside."""
        d_in = np.full(np.broadcast(x, y).shape, np.inf)
        d_out = np.full(d_in.shape, np.inf)
        for a, b in zip(q, np.roll(q, -1, axis=0)):
            t = b - a
            L2 = float(t @ t)
            n_in = np.array([-t[1], t[0]]) / np.sqrt(L2)  # inward normal of a CCW edge
            px, py = x - a[0], y - a[1]
            d_in = np.minimum(d_in, px * n_in[0] + py * n_in[1])
            u = np.clip((px * t[0] + py * t[1]) / L2, 0.0, 1.0)  # the nearest point of the edge
            d_out = np.minimum(d_out, np.hypot(px - u * t[0], py - u * t[1]))
        return np.where(d_in >= 0.0, d_in, -d_out)

    def inside_m(self, x, y, kind: str) -> np.ndarray:
        """Signed distance (m) into the nearest box of ``kind`` at plane points (arrays):
        positive inside, negative outside (-inf without such a region); exact."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        best = np.full(np.broadcast(x, y).shape, -np.inf)
        for k, q in zip(self.kinds, self.quads):
            if k == kind:
                best = np.maximum(best, self._box_m(q, x, y))
        return best

    def cover_m(self, x, y, kind: str) -> np.ndarray:
        """The ground of the regions of ``kind`` at plane points (arrays): positive inside their
        natural outlines, about the distance to the outline in metres (-inf without such a region).
        The outline wanders only within reach of the box's edge (beyond it and a shore, inside and
        out, the field is the rounded box's own distance: the same classes and heights)."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        best = np.full(np.broadcast(x, y).shape, -np.inf)
        for i, (k, q) in enumerate(zip(self.kinds, self.quads)):
            if k != kind:
                continue
            r = min(CORNER_M, 0.25 * float(np.hypot(*(np.roll(q, -1, axis=0) - q).T).min()))
            d = self._box_m(self._shrunk(q, r), x, y) + r  # the corners rounded to r
            band = (d > -(OUTLINE_M + SHORE_M + 50.0)) & (d < OUTLINE_M + 50.0)
            if band.any():
                xb, yb = np.broadcast_to(x, d.shape)[band], np.broadcast_to(y, d.shape)[band]
                f = noise.fbm(xb, yb, self.seed + 601 + 7 * i, OUTLINE_WAVELENGTH_M, octaves=5)
                d[band] += OUTLINE_M * np.tanh(3.0 * f)  # smooth in f: no crease
            best = np.maximum(best, d)
        return best

    @staticmethod
    def _shrunk(q: np.ndarray, r: float) -> np.ndarray:
        """The convex quadrilateral ``q`` (4, 2, counter-clockwise) with its edges moved ``r`` inwards."""
        t = np.roll(q, -1, axis=0) - q  # edge i runs from corner i to corner i + 1
        n = np.column_stack([-t[:, 1], t[:, 0]]) / np.hypot(t[:, 0], t[:, 1])[:, None]  # inward normals
        n_prev = np.roll(n, 1, axis=0)
        return q + r * (n + n_prev) / (1.0 + np.sum(n * n_prev, axis=1))[:, None]


__all__ = ["CORNER_M", "CoverRegion", "ForcedCover", "OUTLINE_M", "OUTLINE_WAVELENGTH_M", "SHORE_M"]
