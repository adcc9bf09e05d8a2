"""Radar-altimeter rows of the filter: range to the terrain predicted from the onboard map.

The radar altimeter reports the leading edge of the ground return: the shortest slant range
to the terrain inside its beam (a cone of half-angle ``beam_half_angle`` about the body's
down axis, :mod:`oins.sensors.radar_altimeter`). The prediction does the same on the
onboard height map (:class:`oins.terrain.onboard_map.OnboardHeightMap`, not the rendering
mesh): the minimum range from the INS position to the map nodes inside the cone. That is
slope-aware by construction (over a slope the nearest point is up-slope, not below the
aircraft). With the nearest node fixed on the map (first order), ``H`` on the position
error (E, N, U) is the unit vector from that node to the aircraft; attitude enters only
through which nodes are inside the cone. ``R = (floor + fraction * range)^2 + map_sigma^2``
from the filter's own (datasheet) values.

Far from a fix the map is not a plane at the scale of the position uncertainty: linearized at
the INS position, these rows keep the horizontal sigma at tens of metres while the error grows
to kilometres (seed-male-jammed, tactical IMU, camera off: position NEES 126 at 400 s into the
outage, 870 000 at its end; 6 without the rows), the classic false lock of terrain-referenced
navigation. So with the filter's horizontal covariance ``P_en_m2`` the row is *statistically*
linearized (Hostetler and Andreas's stochastic linearization, in the statistical-linear-
regression form of sigma-point filters): the predicted range is evaluated on a 7 x 7
Gauss-Hermite grid of horizontal offsets drawn from ``P_en_m2``; its mean is the prediction,
the regression slope is ``H``'s east and north entries, and the scatter about the regression
(what the line misses of the terrain within the uncertainty) is added to ``R``. For a small
``P_en_m2`` this is the first-order row; for a large one the row says little, as it should.
The first return is a minimum over the beam, not smooth in the position: over terrain waving
at 5 sigmas the grid's scatter is 1.5x that of 4000 Monte Carlo draws, on the
safe side (``tests/fusion/test_navigation_loop.py``).

The map's height error is correlated over kilometres and the first return sees relief
between the map's nodes (it reads short over rough ground: about 10 m on the demo's
600 m relief): as white noise that bias dragged the height 6 m off at 1 Hz (NEES 14
instead of 8 without these rows, 120 s of the demo). It is a Gauss-Markov state
(``radalt_bias_sigma_m``, ``radalt_bias_tau_s``: about the time to fly a map error's
correlation length), the rows keep only the sensor's noise. As the map error is a function of
position, ``radalt_bias_correlation_m`` makes the state correlated over a distance flown
instead (its time constant is that over the filter's ground speed). Measured by replaying the
camera-off runs of seed-male-jammed (the README): at 1 km the tactical coast that left its
covariance with 120 s (seed 1: 12 km off at the outage's end, position NEES 7000) ends 98 m
off (NEES 2.3) and all 5 tactical seeds stay consistent (median 98 m instead of 151 m), but
MEMS coasts lose the terrain lock (seed 0: 65 km off, NEES 2e5); at 2 km tactical seed 1
diverges again. No one length is right for every IMU here, so the default stays 120 s.
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth
from oins.fusion import error_model as em
from oins.fusion.measurements import Nominal

IPOS = np.array([em.IE, em.IN, em.IH])


#: probabilists' Gauss-Hermite nodes and weights (7 per axis, the weights summing to 1)
_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(7)
_GH_W = _GH_W / _GH_W.sum()
_GH_GRID = np.array([(a, b) for a in _GH_X for b in _GH_X])  # (49, 2) in sigma units
_GH_WEIGHTS = np.outer(_GH_W, _GH_W).ravel()  # (49,)
#: the largest offset of the grid, in sigmas of the largest axis
GH_REACH = float(np.max(np.abs(_GH_X)) * math.sqrt(2.0))


class RadarAltimeterRow:
    """One radar-altimeter range ``range_m`` against map nodes ``nodes_e_m`` (K, 3) ECEF.

    ``predict(nom)`` is the shortest range to the nodes inside the cone, NaN if none.
    ``P_en_m2`` (2, 2): the filter's covariance of the east and north position error; given,
    the row is statistically linearized over it (module docstring), else linearized at the
    INS position.
    """

    kind = "radalt"

    def __init__(self, range_m: float, nodes_e_m, half_angle_rad: float, sigma_m: float, P_en_m2=None):
        self.z = np.array([float(range_m)])
        self.nodes = np.asarray(nodes_e_m, float).reshape(-1, 3)
        self.cos_half = math.cos(half_angle_rad)
        self.R = np.array([[float(sigma_m) ** 2]])
        self.P_en = None if P_en_m2 is None else np.asarray(P_en_m2, float).reshape(2, 2)

    def _nearest(self, nom: Nominal):
        r_e, _, C_en = nom.ecef()
        d = self.nodes - r_e
        rng = np.linalg.norm(d, axis=1)
        down_e = -(C_en @ nom.nav.C_nb[:, 2])
        inside = (d @ down_e) >= self.cos_half * rng
        if not inside.any():
            return None, None, None
        j = int(np.argmin(np.where(inside, rng, np.inf)))
        return j, rng[j], (r_e - self.nodes[j]) @ C_en / rng[j]

    def _ranges_at(self, nom: Nominal, offsets_en_m) -> np.ndarray:
        """Shortest in-cone range (M,) from the INS position moved by ``offsets_en_m`` (M, 2) E, N."""
        r_e, _, C_en = nom.ecef()
        down_e = -(C_en @ nom.nav.C_nb[:, 2])
        d = self.nodes[None, :, :] - (r_e + offsets_en_m @ C_en[:, :2].T)[:, None, :]  # (M, K, 3)
        rng = np.linalg.norm(d, axis=2)
        inside = (d @ down_e) >= self.cos_half * rng
        return np.where(inside.any(axis=1), np.where(inside, rng, np.inf).min(axis=1), np.nan)

    def _statistical(self, nom: Nominal):
        """(mean range, d range / d (E, N) (2,), residual variance m^2) over ``P_en``, or None."""
        L = np.linalg.cholesky(0.5 * (self.P_en + self.P_en.T) + 1e-9 * np.eye(2))
        dx = _GH_GRID @ L.T  # (25, 2) E, N offsets, m
        z = self._ranges_at(nom, dx)
        if not np.all(np.isfinite(z)):
            return None
        w = _GH_WEIGHTS
        zbar = float(w @ z)
        P_xz = (w * (z - zbar)) @ dx  # (2,)
        h = np.linalg.solve(self.P_en, P_xz)
        var_lin = max(float(w @ (z - zbar) ** 2) - float(h @ self.P_en @ h), 0.0)
        return zbar, h, var_lin

    def predict(self, nom: Nominal) -> np.ndarray:
        j, r, _ = self._nearest(nom)
        return np.array([np.nan if j is None else r + (nom.radalt_bias_m or 0.0)])

    def __call__(self, nom: Nominal):
        j, r, u_n = self._nearest(nom)
        H = np.zeros((1, nom.n_states))
        if j is None:
            return np.array([np.nan]), H, self.R
        H[0, IPOS] = u_n
        R = self.R
        if self.P_en is not None:
            slr = self._statistical(nom)
            if slr is None:
                return np.array([np.nan]), H, self.R
            r, H[0, IPOS[:2]], var_lin = slr
            R = self.R + var_lin
        if nom.n_radalt:
            H[0, nom.block("radalt")] = 1.0
        return np.array([r + (nom.radalt_bias_m or 0.0)]) - self.z, H, R


def map_nodes_e_m(height_map, lat_rad: float, lon_rad: float, radius_m: float, ellipsoid) -> np.ndarray:
    """ECEF positions (K, 3) of the map's grid nodes within ``radius_m`` of a point."""
    x, y, h = height_map.points_within(lat_rad, lon_rad, radius_m)
    lat, lon = height_map.terrain.plane_to_geodetic(x, y)
    return np.column_stack(earth.geodetic_to_ecef(lat, lon, h, ellipsoid))


class RadarAltimeterAiding:
    """Aiding source of :func:`oins.fusion.filter.run_filter`: radar-altimeter rows at ``times_s``.

    data : RadarAltimeterData (the sensor's output: ``t_s``, ``range_m``, ``valid``);
    height_map : the onboard map; cfg : FilterConfig (``radalt_*`` and ``map_sigma_m``).
    """

    kind = "radalt"

    def __init__(self, data, height_map, cfg):
        self.height_map = height_map
        self.cfg = cfg
        t = np.asarray(data.t_s, float)
        step = max(1, int(round(1.0 / (cfg.radalt_rate_hz * np.median(np.diff(t)))))) if len(t) > 1 else 1
        sel = np.arange(0, len(t), step)
        sel = sel[np.asarray(data.valid, bool)[sel] & np.isfinite(np.asarray(data.range_m)[sel])]
        self.times_s = t[sel]
        self._range = dict(zip(np.round(t[sel] * 1e6).astype(np.int64).tolist(), np.asarray(data.range_m)[sel]))
        self.half = math.radians(cfg.radalt_beam_half_angle_deg)

    def blocks(self) -> dict:
        """One Gauss-Markov state for the slowly varying error of the map-predicted range."""
        cfg = self.cfg
        length = cfg.radalt_bias_correlation_m
        return {"radalt_bias_m": 0.0, "radalt_gm": (cfg.radalt_bias_sigma_m, cfg.radalt_bias_tau_s if length is None
                                                    else (lambda v_mps: length / max(v_mps, 1.0)))}

    def update(self, t_s, filt, apply) -> None:
        rng = self._range.get(int(round(t_s * 1e6)))
        if rng is None:
            return
        nom = filt.nominal
        nav = nom.nav
        tilt = math.acos(min(1.0, max(-1.0, float(nav.C_nb[2, 2]))))
        P_en = filt.P[np.ix_(IPOS[:2], IPOS[:2])]
        reach = GH_REACH * math.sqrt(float(np.linalg.eigvalsh(P_en)[-1]))
        if reach > self.cfg.radalt_max_reach_m:
            return  # the map within the uncertainty says next to nothing; the rows would cost K x 49
        radius = (min(float(rng), 1e5) * math.tan(min(self.half + tilt, math.radians(75.0)))
                  + self.height_map.spacing_m + reach)
        nodes = map_nodes_e_m(self.height_map, nav.lat_rad, nav.lon_rad, radius, nom.ellipsoid)
        # white part: the sensor's noise; the map's error and the roughness it misses are the state
        sigma = self.cfg.radalt_sigma_floor_m + self.cfg.radalt_sigma_fraction * float(rng)
        row = RadarAltimeterRow(float(rng), nodes, self.half, sigma, P_en_m2=P_en)
        if not np.isfinite(row.predict(nom)[0]):
            return
        apply([row], [np.array([0])])


__all__ = ["GH_REACH", "RadarAltimeterRow", "RadarAltimeterAiding", "map_nodes_e_m"]
