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

The box's corners are mapped into the terrain plane once (:class:`ForcedCover`); inside the
plane quadrilateral the fields of :mod:`oins.terrain.heightfield` and
:mod:`oins.terrain.landcover` are overridden, by the signed distance to its edges (positive
inside, m), so the cover is a pure function of the plane point like the rest of the terrain.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from oins.schema_types import Section

#: Width of the shore around forced water: the relief rises from the water level over it, m.
SHORE_M = 300.0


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
    """The regions in the terrain plane: convex quadrilaterals (corners from ``to_plane``).

    Parameters
    ----------
    regions : sequence of :class:`CoverRegion`
    to_plane : ``(lat_rad (K,), lon_rad (K,)) -> (x_m (K,), y_m (K,))``, the terrain projection
    """

    def __init__(self, regions, to_plane):
        self.kinds = [r.kind for r in regions]
        self.quads = []
        for r in regions:
            lat = np.radians([r.lat_min_deg, r.lat_min_deg, r.lat_max_deg, r.lat_max_deg])
            lon = np.radians([r.lon_min_deg, r.lon_max_deg, r.lon_max_deg, r.lon_min_deg])
            x, y = to_plane(lat, lon)
            self.quads.append(np.column_stack([x, y]))  # counter-clockwise: SW, SE, NE, NW

    def __bool__(self) -> bool:
        return bool(self.quads)

    def inside_m(self, x, y, kind: str) -> np.ndarray:
        """Signed distance (m) into the nearest region of ``kind`` at plane points (arrays):
        positive inside, negative outside (-inf without such a region). Exact in the slab of
        an edge, a lower bound of the distance near the corners outside."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        best = np.full(np.broadcast(x, y).shape, -np.inf)
        for k, q in zip(self.kinds, self.quads):
            if k != kind:
                continue
            d = np.full(best.shape, np.inf)
            for a, b in zip(q, np.roll(q, -1, axis=0)):
                t = b - a
                n_in = np.array([-t[1], t[0]]) / np.hypot(*t)  # inward normal of a CCW edge
                d = np.minimum(d, (x - a[0]) * n_in[0] + (y - a[1]) * n_in[1])
            best = np.maximum(best, d)
        return best


__all__ = ["CoverRegion", "ForcedCover", "SHORE_M"]
