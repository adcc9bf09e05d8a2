"""The scenario's ``[imu]`` section (validated by pydantic; units in the key names).

Example::

    [imu]
    grade = "tactical"            # ideal | navigation | tactical | mems (one-sigma presets)
    rate_hz = 100.0               # IMU output rate; the scenario step divided by an integer
    oversample = 2                # truth sub-samples per scenario step for the increments
    vertical = "external"         # strapdown vertical channel: free | baro | external
    gyro_bias_deg_h = [1.0, -0.5, 0.8]   # per-axis override: fixed values, not drawn
    accel_bias_mg = [1.0, 1.0, -1.0]
    initial_heading_error_deg = 0.1      # initial alignment errors (seed 4.1)
    initial_attitude_sigma_deg = [0.02, 0.02, 0.1]  # ... plus a draw per seed of these sigmas

Constant errors of the grade (bias, scale factor, misalignment) are drawn per axis from
``N(0, sigma^2)`` with the run's ``"imu"`` random stream; a key given here replaces the
drawn values (constants) or the statistics (noise keys) by the per-axis numbers given.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from oins.schema_types import Section
from oins.sensors import imu

Vec3 = tuple[float, float, float]


class ImuSection(Section):
    """``[imu]``: IMU grade, per-axis overrides, rate, initial alignment errors."""

    grade: Literal["ideal", "navigation", "tactical", "mems"] = "tactical"
    rate_hz: float | None = Field(default=None, gt=0.0, le=2000.0)
    oversample: int = Field(default=2, ge=1, le=16)
    vertical: Literal["free", "baro", "external"] = "external"
    # per-axis overrides (x right wing, y nose, z up)
    gyro_bias_deg_h: Vec3 | None = None
    gyro_scale_ppm: Vec3 | None = None
    gyro_misalignment_mrad: Vec3 | None = None
    gyro_arw_deg_sqrth: Vec3 | None = None
    gyro_bias_instability_deg_h: Vec3 | None = None
    gyro_bias_tau_s: Vec3 | None = None
    accel_bias_mg: Vec3 | None = None
    accel_scale_ppm: Vec3 | None = None
    accel_misalignment_mrad: Vec3 | None = None
    accel_vrw_mps_sqrth: Vec3 | None = None
    accel_bias_instability_mg: Vec3 | None = None
    accel_bias_tau_s: Vec3 | None = None
    # initial alignment errors
    initial_roll_error_deg: float = Field(default=0.0, ge=-30.0, le=30.0)
    initial_pitch_error_deg: float = Field(default=0.0, ge=-30.0, le=30.0)
    initial_heading_error_deg: float = Field(default=0.0, ge=-180.0, le=180.0)
    #: (roll, pitch, heading) one-sigma of the simulated alignment: drawn per seed (stream
    #: ``"imu.alignment"``) and added to the fixed errors above; None = the fixed errors only
    initial_attitude_sigma_deg: Vec3 | None = None

    @field_validator("oversample")
    @classmethod
    def _even(cls, v: int) -> int:
        if v != 1 and v % 2:
            raise ValueError("must be 1 or an even number (increments use the Simpson rule on sub-sample pairs)")
        return v

    def errors(self, rng: np.random.Generator | None) -> imu.ImuErrors:
        """The realization used by a run: grade draws, then the overrides."""
        e = imu.draw_errors(self.grade, rng)
        conv = {
            "gyro_bias_deg_h": ("gyro_bias_radps", imu.DEG_PER_H),
            "gyro_scale_ppm": ("gyro_scale", imu.PPM),
            "gyro_misalignment_mrad": ("gyro_misalignment_rad", imu.MRAD),
            "gyro_arw_deg_sqrth": ("gyro_arw_rad_sqrts", imu.DEG_PER_SQRT_H),
            "gyro_bias_instability_deg_h": ("gyro_gm_sigma_radps", imu.DEG_PER_H),
            "gyro_bias_tau_s": ("gyro_gm_tau_s", 1.0),
            "accel_bias_mg": ("accel_bias_mps2", imu.MG),
            "accel_scale_ppm": ("accel_scale", imu.PPM),
            "accel_misalignment_mrad": ("accel_misalignment_rad", imu.MRAD),
            "accel_vrw_mps_sqrth": ("accel_vrw_mps_sqrts", imu.MPS_PER_SQRT_H),
            "accel_bias_instability_mg": ("accel_gm_sigma_mps2", imu.MG),
            "accel_bias_tau_s": ("accel_gm_tau_s", 1.0),
        }
        kw = {}
        for key, (field, unit) in conv.items():
            v = getattr(self, key)
            if v is not None:
                kw[field] = np.asarray(v, float) * unit
        return e.with_(**kw) if kw else e

    def initial_attitude_error_rad(self, rng: np.random.Generator | None = None) -> tuple[float, float, float]:
        """(roll, pitch, heading) alignment errors, rad (simulator side): the fixed keys, plus a
        draw of ``initial_attitude_sigma_deg`` from ``rng`` (the run's ``"imu.alignment"``
        stream) when both are given."""
        e = np.radians([self.initial_roll_error_deg, self.initial_pitch_error_deg, self.initial_heading_error_deg])
        if self.initial_attitude_sigma_deg is not None and rng is not None:
            e = e + np.radians(self.initial_attitude_sigma_deg) * rng.standard_normal(3)
        return float(e[0]), float(e[1]), float(e[2])

    def initial_attitude_sigma_rad(self) -> np.ndarray:
        """(3,) rms of the alignment errors (roll, pitch, heading), rad: fixed and drawn parts."""
        fixed = np.radians([self.initial_roll_error_deg, self.initial_pitch_error_deg, self.initial_heading_error_deg])
        drawn = np.radians(self.initial_attitude_sigma_deg) if self.initial_attitude_sigma_deg is not None else 0.0
        return np.hypot(fixed, drawn)

    def decimation(self, time_step_s: float) -> int:
        """Scenario steps per IMU interval; raises if ``rate_hz`` is not step / integer."""
        from oins.errors import ValidationError

        if self.rate_hz is None:
            return 1
        d = 1.0 / (self.rate_hz * time_step_s)
        n = int(round(d))
        if n < 1 or abs(d - n) > 1e-9 * max(1.0, d):
            raise ValidationError("imu.rate_hz", f"1/(time_step_s * integer) (time step {time_step_s} s)", self.rate_hz)
        return n
