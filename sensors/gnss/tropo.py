"""Troposphere: Saastamoinen zenith delay with a standard atmosphere and an elevation mapping.

Zenith delays (Saastamoinen 1972, as in RTKLIB ``tropmodel``): with pressure ``P`` hPa,
temperature ``T`` K and water-vapour pressure ``e`` hPa of the standard atmosphere at the
receiver height ``h`` (``P = 1013.25 (1 - 2.2557e-5 h)^5.2568``, ``T = 288.15 - 6.5e-3 h``,
relative humidity 50 % scaled by ``exp(-6.396e-4 h)``)::

    zhd = 0.0022768 P / (1 - 0.00266 cos 2 lat - 0.00028 h_km)
    zwd = 0.002277 (1255 / T + 0.05) e

Slant = ``(zhd + zwd) m(E)`` with the mapping ``m(E) = 1.001 / sqrt(0.002001 + sin^2 E)``
(RTCA DO-229). At sea level this gives the seed's 2.3 m at zenith and about 23 m at 5 deg.
Truth = model times ``(1 + e(t))`` with a Gauss-Markov relative error (tau 1 h) of rms
``residual`` (seed: models remove about 90 %), mostly common to all satellites.
"""

from __future__ import annotations


import numpy as np

from oins.sensors.gnss.model_error import DelayModelError

COMMON_SHARE = 0.8
#: Residual after the receiver's correction (common share, correlation times common / per satellite).
MODEL_ERROR = DelayModelError(COMMON_SHARE, 3600.0, 900.0)


def standard_atmosphere(h_m):
    """(pressure hPa, temperature K, water-vapour pressure hPa) at height ``h_m`` (clipped to >= 0)."""
    h = np.maximum(np.asarray(h_m, dtype=float), 0.0)
    p = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    t = 288.15 - 6.5e-3 * h
    humi = 0.5 * np.exp(-6.396e-4 * h)
    e = 6.108 * humi * np.exp((17.15 * t - 4684.0) / (t - 38.45))
    return p, t, e


def zenith_delay_m(lat_rad, h_m):
    """Saastamoinen zenith hydrostatic + wet delay, m."""
    p, t, e = standard_atmosphere(h_m)
    h_km = np.maximum(np.asarray(h_m, dtype=float), 0.0) / 1000.0
    zhd = 0.0022768 * p / (1.0 - 0.00266 * np.cos(2.0 * np.asarray(lat_rad)) - 0.00028 * h_km)
    zwd = 0.002277 * (1255.0 / t + 0.05) * e
    return zhd + zwd


def mapping(el_rad):
    """Elevation mapping function (RTCA DO-229), dimensionless."""
    s = np.sin(el_rad)
    return 1.001 / np.sqrt(0.002001 + s * s)


def delay_m(lat_rad, h_m, el_rad):
    """Slant tropospheric delay, m (broadcasts)."""
    return zenith_delay_m(lat_rad, h_m) * mapping(el_rad)
