"""Radar altimeter: the leading edge of the ground return inside the antenna beam.

A pulsed radar altimeter measures the range of the first return, i.e. the shortest slant
range to the terrain inside its beam (a cone of half-angle ``beam_half_angle`` about the
body's down axis ``-z_b``). Over flat ground and with a tilt below the half-angle that is the
vertical height above ground whatever the attitude; over relief it is the nearest hill
inside the beam. The range is found by ray casting on the same terrain meshes the camera
sees (:class:`oins.terrain.raycast.TerrainRaycaster`): a coarse bundle of rays over the
beam (with a dense ring on its edge), then a fine bundle around the shortest one. Errors: a constant bias, and white noise
``sigma = noise_floor_m + noise_fraction * range``; no return beyond ``max_range_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from oins import earth
from oins.rotations import C_nb_from_euler
from oins.schema_types import Section

RADALT_COLUMNS = ("t_s", "range_m", "true_range_m", "valid")


class RadarAltimeterConfig(Section):
    """``[radar_altimeter]``: a long-range radar altimeter under the fuselage."""

    rate_hz: float = Field(default=10.0, gt=0.0, le=200.0)
    beam_half_angle_deg: float = Field(default=20.0, gt=0.0, le=60.0)
    max_range_m: float = Field(default=8000.0, gt=0.0, le=30000.0)
    noise_floor_m: float = Field(default=0.5, ge=0.0, le=100.0)  #: white noise, 1 sigma, at zero range
    noise_fraction: float = Field(default=0.002, ge=0.0, le=0.1)  #: white noise per metre of range
    bias_m: float = Field(default=0.0, ge=-100.0, le=100.0)


def _cone(half_angle_rad: float, rings: int, per_ring: int) -> np.ndarray:
    """Unit directions (K, 3) of a cone about +z: the axis and ``rings`` rings of ``per_ring`` rays."""
    dirs = [np.array([[0.0, 0.0, 1.0]])]
    for k in range(1, rings + 1):
        a = half_angle_rad * k / rings
        az = 2.0 * np.pi * (np.arange(per_ring) + 0.5 * (k % 2)) / per_ring
        dirs.append(np.column_stack([np.sin(a) * np.cos(az), np.sin(a) * np.sin(az), np.full(per_ring, np.cos(a))]))
    return np.concatenate(dirs)


def _cross(a, b) -> list[float]:
    """``np.cross`` of two 3-vectors in Python floats (the same products and differences, no array overhead)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]


def _frame_about(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is ``axis`` (unit)."""
    a = np.asarray(axis, dtype=np.float64).tolist()
    x = np.array(_cross((1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0), a))
    x /= np.linalg.norm(x)
    return np.ascontiguousarray(np.array([x.tolist(), _cross(a, x.tolist()), a]).T)  # as column_stack


@dataclass
class RadarAltimeterData:
    """Samples: ``t_s`` (N,), measured ``range_m`` (N,, NaN without a return), noise-free
    ``true_range_m`` (N,), ``valid`` (N,) bool."""

    t_s: np.ndarray
    range_m: np.ndarray
    true_range_m: np.ndarray
    valid: np.ndarray

    def table(self) -> np.ndarray:
        return np.column_stack([self.t_s, self.range_m, self.true_range_m, self.valid.astype(float)])


class RadarAltimeter:
    """Shortest slant range inside the beam, by ray casting on terrain tiles.

    Parameters
    ----------
    terrain : oins.terrain.tiles.TerrainModel
    config : RadarAltimeterConfig
    """

    def __init__(self, terrain, config: RadarAltimeterConfig):
        from oins.terrain.raycast import TerrainRaycaster

        self.terrain = terrain
        self.config = config
        self.caster = TerrainRaycaster(terrain)
        half = np.radians(config.beam_half_angle_deg)
        # 12 rings of 24 rays, plus a dense ring on the beam edge (where the first return is
        # when the beam is tilted more than its half-angle)
        edge = _cone(half, 1, 360)[1:]
        self._coarse = np.concatenate([_cone(half, 12, 24), edge])
        self._fine_half_rad = 1.5 * half / 12
        self._fine = _cone(self._fine_half_rad, 6, 12)

    def true_range_m(self, pos_e_m, C_eb) -> float:
        """Noise-free shortest range (m) inside the beam from ``pos_e_m`` (3,) ECEF with body
        attitude ``C_eb`` (3, 3); NaN without a return within ``max_range_m``."""
        pos = np.asarray(pos_e_m, dtype=np.float64)
        lat, lon, h = earth.ecef_to_geodetic(*pos, self.terrain.ellipsoid)
        x, y = self.terrain.geodetic_to_plane(lat, lon)
        ix, iy = self.terrain.tile_index(x, y)
        # tiles under the beam's footprint (its radius above the lowest terrain, plus the tilt)
        agl = min(self.config.max_range_m, max(float(h) - self.terrain.height_range_m[0], 1.0))
        tilt = np.arccos(np.clip(-np.asarray(C_eb)[:, 2] @ (-earth.C_en(lat, lon)[:, 2]), -1.0, 1.0))
        ang = min(np.radians(self.config.beam_half_angle_deg) + tilt, np.radians(80.0))
        reach = int(np.ceil(agl * np.tan(ang) / self.terrain.config.tile_size_m))
        keys = {(int(ix) + i, int(iy) + j) for i in range(-reach, reach + 1) for j in range(-reach, reach + 1)}
        self.caster.prepare_tiles(keys, pos)
        down = -np.asarray(C_eb, dtype=np.float64)[:, 2]
        R = _frame_about(down)
        t, hit = self.caster.cast_rays(pos, self._coarse @ R.T)
        if not hit.any():
            return float("nan")
        best = self._coarse[int(np.argmin(np.where(hit, t, np.inf)))] @ R.T
        fine = self._fine @ _frame_about(best).T
        t2, hit2 = self.caster.cast_rays(pos, fine)
        # the fine bundle may poke outside the beam: keep the rays inside it
        inside = fine @ down >= np.cos(np.radians(self.config.beam_half_angle_deg)) - 1e-12
        rng = float(min(np.min(np.where(hit, t, np.inf)), np.min(np.where(hit2 & inside, t2, np.inf))))
        return rng if rng <= self.config.max_range_m else float("nan")

    def simulate(self, truth, rng: np.random.Generator, progress=None) -> RadarAltimeterData:
        """Sample along a :class:`oins.scenarios.trajectory.Trajectory` at ``config.rate_hz``;
        ``progress`` is called with the fraction of samples cast (0..1)."""
        cfg = self.config
        dt = 1.0 / cfg.rate_hz
        n = int(np.floor((truth.t_s[-1] - truth.t_s[0]) / dt + 1e-9)) + 1
        ts = truth.t_s[0] + dt * np.arange(n)
        idx = np.clip(np.searchsorted(truth.t_s, ts - 1e-9), 0, len(truth.t_s) - 1)
        lat, lon, h = truth.lat_rad[idx], truth.lon_rad[idx], truth.h_m[idx]
        pos = np.column_stack(earth.geodetic_to_ecef(lat, lon, h, truth.ellipsoid))
        C_eb = earth.C_en(lat, lon) @ C_nb_from_euler(truth.roll_rad[idx], truth.pitch_rad[idx], truth.heading_rad[idx])
        true_r = np.empty(n)
        for i, (p, C) in enumerate(zip(pos, C_eb)):
            if progress is not None and i % max(1, n // 50) == 0:
                progress(i / n)
            true_r[i] = self.true_range_m(p, C)
        if progress is not None:
            progress(1.0)
        valid = np.isfinite(true_r)
        sigma = cfg.noise_floor_m + cfg.noise_fraction * np.where(valid, true_r, 0.0)
        meas = np.where(valid, true_r + cfg.bias_m + sigma * rng.standard_normal(n), np.nan)
        return RadarAltimeterData(ts, meas, true_r, valid)


def stage_radar_altimeter(ctx) -> None:
    """Pipeline stage ``radar_altimeter`` (after ``render``, whose terrain it shares): runs when
    the scenario has ``[radar_altimeter]``; writes ``radalt.parquet`` and ``metrics["radar_altimeter"]``."""
    cfg = ctx.scenario.radar_altimeter
    if cfg is None:
        return
    renderer = ctx.products.get("renderer")
    if renderer is not None:
        terrain = renderer.terrain
    else:
        from oins.terrain.tiles import TerrainModel

        terrain = TerrainModel.from_scenario(ctx.scenario)
    data = RadarAltimeter(terrain, cfg).simulate(ctx.truth, ctx.rng("radar_altimeter"),
                                                 progress=ctx.progress("radar altimeter"))
    from oins import io

    io.write_table(ctx.out_dir / "radalt", RADALT_COLUMNS, data.table(), fmt="%.12g")
    ctx.products["radar_altimeter"] = data
    err = (data.range_m - data.true_range_m)[data.valid]
    ctx.metrics["radar_altimeter"] = {
        "samples": int(len(data.t_s)),
        "valid_fraction": float(np.mean(data.valid)),
        "range_error_rms_m": float(np.sqrt(np.mean(err**2))) if err.size else None,
        "true_range_min_m": float(np.nanmin(data.true_range_m)) if data.valid.any() else None,
    }
