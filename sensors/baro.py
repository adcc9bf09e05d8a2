"""Barometric altimeter: the true atmosphere, the sensor's pressure errors, the ISA conversion.

The air the aircraft flies through is a standard-lapse atmosphere that differs from the ISA
by a temperature offset ``dT`` and a sea-level pressure ``p_sl``::

    T(h) = T0 + dT - L h,     p(h) = p_sl ((T0 + dT - L h) / (T0 + dT)) ** (g0 M / (R L))

The sensor measures ``p + b_GM(t) + w`` (Gauss-Markov drift and white noise, Pa) and
indicates the pressure altitude of the ISA referenced to the altimeter setting
``QNH = p_sl + qnh_error``::

    h_ind = (T0 / L) (1 - (p_meas / QNH) ** (R L / (g0 M)))

So a warm day makes the altimeter read low by about ``h dT / (T0 + dT)`` (the classic
temperature error) and a wrong QNH shifts it by ``1 / (rho g) = 8.3 m/hPa`` at sea level. Heights are
treated as heights above mean sea level (ellipsoidal heights are used for them; the geoid
undulation is a constant offset over a flight). Valid in the troposphere (h < 11 km).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from oins.errors import ValidationError
from oins.schema_types import Section
from oins.sensors.gauss_markov import gauss_markov

#: ISA sea-level temperature, K; lapse rate, K/m; sea-level pressure, Pa.
ISA_T0_K = 288.15
ISA_LAPSE_KPM = 0.0065
ISA_P0_PA = 101325.0
#: Standard gravity, m/s^2; molar mass of dry air, kg/mol; gas constant, J/(mol K).
G0_MPS2 = 9.80665
M_AIR_KGPMOL = 0.0289644
R_GAS = 8.31446
#: Exponent g0 M / (R L) of the barometric formula (5.2559).
ISA_EXPONENT = G0_MPS2 * M_AIR_KGPMOL / (R_GAS * ISA_LAPSE_KPM)
TROPOPAUSE_M = 11000.0

BARO_COLUMNS = ("t_s", "pressure_pa", "h_baro_m", "h_true_m")


class BaroConfig(Section):
    """``[baro]``: barometric altimeter and the day's atmosphere."""

    rate_hz: float = Field(default=25.0, gt=0.0, le=1000.0)
    noise_pa: float = Field(default=1.5, ge=0.0, le=1000.0)  #: white noise, 1 sigma
    drift_sigma_pa: float = Field(default=20.0, ge=0.0, le=5000.0)  #: Gauss-Markov drift, steady 1 sigma
    drift_tau_s: float = Field(default=1800.0, gt=0.0)
    temperature_offset_k: float = Field(default=10.0, ge=-60.0, le=60.0)  #: day's deviation from ISA
    sea_level_pressure_pa: float = Field(default=101325.0, ge=85000.0, le=110000.0)
    qnh_error_pa: float = Field(default=0.0, ge=-5000.0, le=5000.0)  #: altimeter setting minus true p_sl


def pressure_pa(h_m, temperature_offset_k: float = 0.0, sea_level_pressure_pa: float = ISA_P0_PA):
    """Static pressure at height ``h_m`` in a standard-lapse atmosphere offset by ``dT`` from ISA, Pa."""
    h = np.asarray(h_m, dtype=float)
    if np.any(h >= TROPOPAUSE_M):
        raise ValidationError("h_m", f"below the tropopause ({TROPOPAUSE_M:g} m) for the baro model", float(h.max()))
    t_sl = ISA_T0_K + temperature_offset_k
    return sea_level_pressure_pa * ((t_sl - ISA_LAPSE_KPM * h) / t_sl) ** ISA_EXPONENT


def pressure_altitude_m(p_pa, qnh_pa: float = ISA_P0_PA):
    """ISA pressure altitude (m) of static pressure ``p_pa`` with altimeter setting ``qnh_pa``."""
    return ISA_T0_K / ISA_LAPSE_KPM * (1.0 - (np.asarray(p_pa, dtype=float) / qnh_pa) ** (1.0 / ISA_EXPONENT))


@dataclass
class BaroData:
    """Baro samples: ``t_s`` (N,), ``pressure_pa`` (N,) measured, ``h_baro_m`` (N,) indicated, ``h_true_m`` (N,)."""

    t_s: np.ndarray
    pressure_pa: np.ndarray
    h_baro_m: np.ndarray
    h_true_m: np.ndarray

    def table(self) -> np.ndarray:
        return np.column_stack([self.t_s, self.pressure_pa, self.h_baro_m, self.h_true_m])

    def held_at(self, t_s) -> np.ndarray:
        """Indicated height held from the latest sample at or before each ``t_s`` (m)."""
        k = np.searchsorted(self.t_s, np.asarray(t_s, dtype=float) + 1e-9, side="right") - 1
        return self.h_baro_m[np.clip(k, 0, len(self.t_s) - 1)]


def simulate(t_s, h_true_m, cfg: BaroConfig, rng: np.random.Generator) -> BaroData:
    """Sample the altimeter at ``cfg.rate_hz`` along a height history.

    Parameters
    ----------
    t_s : (N,) increasing times of the height history, s
    h_true_m : (N,) true height, m
    cfg : BaroConfig
    rng : random generator (the run's ``"baro"`` stream)
    """
    t = np.asarray(t_s, dtype=float)
    h = np.asarray(h_true_m, dtype=float)
    if t.ndim != 1 or h.shape != t.shape or len(t) < 2:
        raise ValidationError("t_s, h_true_m", "two 1-D arrays of the same length >= 2", (t.shape, h.shape))
    dt = 1.0 / cfg.rate_hz
    ts = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    hs = np.interp(ts, t, h)
    p = pressure_pa(hs, cfg.temperature_offset_k, cfg.sea_level_pressure_pa)
    rng_drift, rng_noise = rng.spawn(2)  # one stream each: a shorter run is a prefix of a longer one
    drift = cfg.drift_sigma_pa * gauss_markov((len(ts),), dt, cfg.drift_tau_s, rng_drift) if cfg.drift_sigma_pa else 0.0
    noise = cfg.noise_pa * rng_noise.standard_normal(len(ts)) if cfg.noise_pa else 0.0
    p_meas = p + drift + noise
    h_ind = pressure_altitude_m(p_meas, cfg.sea_level_pressure_pa + cfg.qnh_error_pa)
    return BaroData(ts, p_meas, h_ind, hs)


def stage_baro(ctx) -> None:
    """Pipeline stage ``baro``: runs when the scenario has ``[baro]`` or its IMU's vertical
    channel is baro-damped; writes ``baro.parquet``, adds ``metrics["baro"]`` and leaves
    ``ctx.products["baro"]`` (:class:`BaroData`) for the inertial stage."""
    cfg = ctx.scenario.baro
    imu = ctx.scenario.imu
    if cfg is None and not (imu is not None and imu.vertical == "baro"):
        return
    cfg = cfg or BaroConfig()
    data = simulate(ctx.truth.t_s, ctx.truth.h_m, cfg, ctx.rng("baro"))
    from oins import io

    io.write_table(ctx.out_dir / "baro", BARO_COLUMNS, data.table(), fmt="%.12g")
    err = data.h_baro_m - data.h_true_m
    ctx.products["baro"] = data
    ctx.metrics["baro"] = {
        "samples": int(len(data.t_s)),
        "height_error_mean_m": float(np.mean(err)),
        "height_error_rms_m": float(np.sqrt(np.mean(err**2))),
        "height_error_max_abs_m": float(np.max(np.abs(err))),
    }
