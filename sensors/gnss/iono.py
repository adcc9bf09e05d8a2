"""Ionosphere: Klobuchar-type single-layer model with the seed's magnitudes.

The vertical delay follows Klobuchar's half-cosine in the local time ``t`` of the
ionospheric pierce point (IS-GPS-200 20.3.3.5.2.5), but with the amplitudes given by the
seed (introduction): ``night_zenith_m`` (3 m) at night and ``day_zenith_m`` (15 m) at
the 14:00 peak::

    I_z = night + (day - night) cos(2 pi (t - 50400) / P)   if |.| < pi/2, else night

with ``P = 86400 s`` (a day-time bump from 08:00 to 20:00 local time). The slant delay is
``F I_z`` with Klobuchar's obliquity factor ``F = 1 + 16 (0.53 - E)^3`` (E in
semicircles). The delay is on L1; GLONASS L1 (1602 MHz) scales by ``(f_L1 / f)^2``.

Truth: the model times ``(1 + e_c(t) + e_s(t))`` with Gauss-Markov relative errors, a
common one (TEC scale, tau 30 min, 85 % of the variance) and one per satellite (pierce-point
structure, 10 min), of total rms ``residual`` (seed: about 25 % left after a
single-frequency model). The receiver's correction is the model itself; its error
covariance is ``diag((s_ind I_i)^2) + s_c^2 I I^T`` (see :class:`oins.sensors.gnss.model_error.DelayModelError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oins.sensors.gnss.model_error import DelayModelError

F_L1_HZ = 1575.42e6
F_GLO_L1_HZ = 1602.0e6
F_GLO_STEP_HZ = 0.5625e6
PEAK_LOCAL_TIME_S = 50400.0
PERIOD_S = 86400.0
#: share of the residual variance that is common to all satellites (a TEC scale error: the
#: dominant error of Klobuchar-type models)
COMMON_SHARE = 0.85
#: Residual after the receiver's correction (common share, correlation times common / per satellite).
MODEL_ERROR = DelayModelError(COMMON_SHARE, 1800.0, 600.0)


def glonass_l1_hz(channel):
    """GLONASS L1 FDMA carrier of frequency channel ``k``, Hz."""
    return F_GLO_L1_HZ + F_GLO_STEP_HZ * np.asarray(channel, dtype=float)


@dataclass(frozen=True)
class KlobucharIono:
    night_zenith_m: float = 3.0
    day_zenith_m: float = 15.0

    def zenith_delay_m(self, local_time_s):
        """Vertical L1 delay, m, at pierce-point local time (s of day)."""
        x = 2.0 * math.pi * (np.mod(local_time_s, 86400.0) - PEAK_LOCAL_TIME_S) / PERIOD_S
        bump = np.where(np.abs(x) < math.pi / 2.0, np.cos(x), 0.0)
        return self.night_zenith_m + (self.day_zenith_m - self.night_zenith_m) * bump

    @staticmethod
    def obliquity(el_rad):
        """Klobuchar's slant factor F(E) (E = elevation)."""
        e_sc = np.asarray(el_rad) / math.pi
        return 1.0 + 16.0 * (0.53 - e_sc) ** 3

    def delay_m(self, t_gps_s, lat_rad, lon_rad, el_rad, az_rad, freq_hz=F_L1_HZ):
        """Slant delay, m (broadcasts). ``t_gps_s``: GPS seconds; receiver ``lat, lon``; satellite ``el, az``."""
        e_sc = np.asarray(el_rad) / math.pi
        psi = 0.0137 / (e_sc + 0.11) - 0.022  # earth angle, semicircles
        phi_i = np.clip(np.asarray(lat_rad) / math.pi + psi * np.cos(az_rad), -0.416, 0.416)
        lam_i = np.asarray(lon_rad) / math.pi + psi * np.sin(az_rad) / np.cos(phi_i * math.pi)
        t_local = np.mod(43200.0 * lam_i + t_gps_s, 86400.0)
        scale = (F_L1_HZ / np.asarray(freq_hz, dtype=float)) ** 2
        return self.obliquity(el_rad) * self.zenith_delay_m(t_local) * scale
