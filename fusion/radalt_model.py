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

The map's height error is correlated over kilometres and the first return sees relief
between the map's nodes (it reads short over rough ground: about 10 m on the demo's
600 m relief): as white noise that bias dragged the height 6 m off at 1 Hz (NEES 14
instead of 8 without these rows, 120 s of the demo). It is a Gauss-Markov state
(``radalt_bias_sigma_m``, ``radalt_bias_tau_s``: about the time to fly a map error's
correlation length), the rows keep only the sensor's noise.
"""

from __future__ import annotations

import math

import numpy as np

from oins import earth
from oins.fusion import error_model as em
from oins.fusion.measurements import Nominal

IPOS = np.array([em.IE, em.IN, em.IH])


class RadarAltimeterRow:
    """One radar-altimeter range ``range_m`` against map nodes ``nodes_e_m`` (K, 3) ECEF.

    ``predict(nom)`` is the shortest range to the nodes inside the cone, NaN if none.
    """

    kind = "radalt"

    def __init__(self, range_m: float, nodes_e_m, half_angle_rad: float, sigma_m: float):
        self.z = np.array([float(range_m)])
        self.nodes = np.asarray(nodes_e_m, float).reshape(-1, 3)
        self.cos_half = math.cos(half_angle_rad)
        self.R = np.array([[float(sigma_m) ** 2]])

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

    def predict(self, nom: Nominal) -> np.ndarray:
        j, r, _ = self._nearest(nom)
        return np.array([np.nan if j is None else r + (nom.radalt_bias_m or 0.0)])

    def __call__(self, nom: Nominal):
        j, r, u_n = self._nearest(nom)
        H = np.zeros((1, nom.n_states))
        if j is None:
            return np.array([np.nan]), H, self.R
        H[0, IPOS] = u_n
        if nom.n_radalt:
            H[0, nom.block("radalt")] = 1.0
        return np.array([r + (nom.radalt_bias_m or 0.0)]) - self.z, H, self.R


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
        return {"radalt_bias_m": 0.0, "radalt_gm": (self.cfg.radalt_bias_sigma_m, self.cfg.radalt_bias_tau_s)}

    def update(self, t_s, filt, apply) -> None:
        rng = self._range.get(int(round(t_s * 1e6)))
        if rng is None:
            return
        nom = filt.nominal
        nav = nom.nav
        tilt = math.acos(min(1.0, max(-1.0, float(nav.C_nb[2, 2]))))
        radius = min(float(rng), 1e5) * math.tan(min(self.half + tilt, math.radians(75.0))) + self.height_map.spacing_m
        nodes = map_nodes_e_m(self.height_map, nav.lat_rad, nav.lon_rad, radius, nom.ellipsoid)
        # white part: the sensor's noise; the map's error and the roughness it misses are the state
        sigma = self.cfg.radalt_sigma_floor_m + self.cfg.radalt_sigma_fraction * float(rng)
        row = RadarAltimeterRow(float(rng), nodes, self.half, sigma)
        if not np.isfinite(row.predict(nom)[0]):
            return
        apply([row], [np.array([0])])


__all__ = ["RadarAltimeterRow", "RadarAltimeterAiding", "map_nodes_e_m"]
