"""The onboard height map's error as a field of filter states: node values on a lattice.

An SRTM-like map errs in waves kilometres long, so the landmarks started on it near each other
share their height error, and landmarks a few kilometres apart do not. Taken as independent
(``[filter] map_sigma_m`` per point) the filter averages that common error away and grows
overconfident in its height and position; taken as one common state it cannot follow a field
that changes across one camera footprint (4.5 km at 4000 m). Here the error is

    e(p) = sum_k w_k(p) n_k,    w = phi / sqrt(sum phi^2),

the four corners ``k`` of the lattice cell holding ``p`` with bilinear weights ``phi``,
independent node values ``n_k ~ N(0, sigma^2)``: ``var e(p) = sigma^2`` everywhere, points in one
cell share most of their error, points two cells apart none. (The price of the stationary variance: the
weights do not sum to 1, so equal node values read as that value at the nodes and twice it at a
cell's centre; the map's error is a random field, not an offset, and the radar altimeter's and
baro's bias states hold offsets.) ``sigma`` and the lattice spacing
are the estimator's own assumptions (``[filter] map_bias_sigma_m``, ``map_bias_correlation_m``:
a map datasheet's accuracy and correlation length), the lattice lies in a local east-north plane
whose origin is the filter's position at the first landmark start; nothing of the simulator's
error field is read.

The node values are constants (the map does not change): the filter's block ``map`` holds
``map_field_nodes`` slots (:class:`oins.fusion.measurements.Nominal` ``map_bias_m`` (K,) values, the
map's height above the ground, m, and ``map_node`` (K, 2) lattice indices, :data:`FREE` where
unused). A node is started (zero estimate, prior ``sigma``, no cross-covariance: nodes are
independent a priori) when a landmark is started in one of its cells, and dropped
(marginalized) when the slots are full and a nearer one is needed. What the field does not hold
(the map's relief between its grid nodes, the departure from the tangent plane) stays the
landmark's own ``map_sigma_m``. The field's gradient (about sigma / spacing, 0.0025 for 5 m
over 2 km) is left out of the landmark's slope.
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth

#: Lattice index of a free slot (both columns).
FREE = np.iinfo(np.int64).min


class MapErrorGrid:
    """The lattice: spacing ``spacing_m``, origin (``lat0_rad``, ``lon0_rad``), east-north metres."""

    def __init__(self, lat0_rad: float, lon0_rad: float, spacing_m: float, ellipsoid: earth.Ellipsoid):
        m_m, n_m = earth.radii_of_curvature(lat0_rad, ellipsoid)
        self.lat0, self.lon0, self.spacing_m = float(lat0_rad), float(lon0_rad), float(spacing_m)
        self._k_e, self._k_n = float(n_m * math.cos(lat0_rad)), float(m_m)

    def plane_m(self, lat_rad, lon_rad) -> tuple[np.ndarray, np.ndarray]:
        """(east, north) m of geodetic points (arrays, rad) from the origin."""
        return ((np.asarray(lon_rad, float) - self.lon0) * self._k_e,
                (np.asarray(lat_rad, float) - self.lat0) * self._k_n)

    def corners(self, lat_rad, lon_rad) -> tuple[np.ndarray, np.ndarray]:
        """Lattice indices (K, 4, 2) of the cell corners of each point and their weights (K, 4)
        (``sum w^2 = 1``)."""
        e, n = self.plane_m(np.atleast_1d(lat_rad), np.atleast_1d(lon_rad))
        gx, gy = e / self.spacing_m, n / self.spacing_m
        i0, j0 = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
        a, b = gx - i0, gy - j0
        phi = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=1)
        ij = np.stack([np.stack([i0, j0], 1), np.stack([i0 + 1, j0], 1), np.stack([i0, j0 + 1], 1),
                       np.stack([i0 + 1, j0 + 1], 1)], axis=1)
        return ij, phi / np.sqrt(np.sum(phi**2, axis=1, keepdims=True))

    def centre_m(self, ij) -> np.ndarray:
        """(K, 2) east-north m of lattice nodes ``ij`` (K, 2)."""
        return np.asarray(ij, float) * self.spacing_m


def node_slots(nom, ij) -> np.ndarray:
    """Slot of each lattice node ``ij`` (..., 2) among the nominal's map slots, -1 where not started."""
    ij = np.asarray(ij, np.int64)
    out = np.full(ij.shape[:-1], -1, np.int64)
    if nom.map_node is None:
        return out
    for s, (i, j) in enumerate(nom.map_node.tolist()):
        if i != FREE:
            out[(ij[..., 0] == i) & (ij[..., 1] == j)] = s
    return out


def field_m(nom, grid: MapErrorGrid, lat_rad, lon_rad) -> np.ndarray:
    """(K,) estimated map error (the map's height above the ground, m) at geodetic points; nodes
    not started count as their prior mean, 0."""
    ij, w = grid.corners(lat_rad, lon_rad)
    slots = node_slots(nom, ij)
    vals = np.where(slots >= 0, np.asarray(nom.map_bias_m, float)[np.maximum(slots, 0)], 0.0)
    return np.sum(w * vals, axis=1)


class CorrectedMap:
    """The onboard map ``height_map`` less the filter's estimate of its error field
    (:func:`field_m` of ``nom`` on ``grid``): ``height_m(lat_rad, lon_rad)``; ``slope`` is the map's
    (the field's gradient is left out, module docstring)."""

    def __init__(self, height_map, nom, grid: MapErrorGrid):
        self.map, self.nom, self.grid = height_map, nom, grid

    def height_m(self, lat_rad, lon_rad):
        return self.map.height_m(lat_rad, lon_rad) - field_m(self.nom, self.grid, lat_rad, lon_rad)

    def slope(self, lat_rad, lon_rad):
        return self.map.slope(lat_rad, lon_rad)


def ensure_nodes(filt, grid: MapErrorGrid, ij, sigma_m: float, counts: dict | None = None) -> np.ndarray:
    """Start the lattice nodes ``ij`` (4, 2) of one cell where they are not yet states; returns
    their slots (4,). A full block gives up the started node farthest from this cell (never one
    of its four). ``counts`` (optional): ``map_nodes_started`` and ``map_nodes_dropped`` are
    incremented."""
    ij = np.asarray(ij, np.int64)
    slots = node_slots(filt.nominal, ij)
    for q in np.flatnonzero(slots < 0).tolist():
        free = filt.free_map_slots()
        if free.size:
            s = int(free[0])
        else:
            nodes = filt.nominal.map_node
            d = np.linalg.norm(grid.centre_m(nodes) - grid.centre_m(ij).mean(axis=0), axis=1)
            d[slots[slots >= 0]] = -1.0
            s = int(np.argmax(d))
            filt.drop_map_node(s)
            if counts is not None:
                counts["map_nodes_dropped"] = counts.get("map_nodes_dropped", 0) + 1
        filt.start_map_node(s, ij[q], sigma_m)
        if counts is not None:
            counts["map_nodes_started"] = counts.get("map_nodes_started", 0) + 1
        slots[q] = s
    return slots


__all__ = ["FREE", "MapErrorGrid", "node_slots", "field_m", "CorrectedMap", "ensure_nodes"]
