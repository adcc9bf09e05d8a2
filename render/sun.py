"""The sun: its position from UTC time and place (astral), and the clear-sky irradiance it gives.

Position
    :func:`sun_az_el_rad` asks ``astral.sun`` (NOAA's solar-position algorithm) for the
    azimuth (from true north, clockwise) and the refraction-corrected elevation of the sun
    seen from a geodetic latitude / longitude at a UTC instant.
Irradiance (relative to the solar constant in the visible band, so 1 = the sun overhead
outside the atmosphere)
    Direct normal ``E_b = tau ** m`` with the air mass ``m`` of Kasten & Young (1989) and the
    zenith transmittance ``tau`` (``[light] turbidity``); diffuse horizontal sky light
    ``E_d = sin(el) (0.271 - 0.294 E_b)`` (Liu & Jordan 1960). Below the horizon both are 0.
"""

from __future__ import annotations

import datetime as dt
import math

import numpy as np

#: Solar irradiance in 400..700 nm at the top of the atmosphere, W m^-2 (ASTM E-490, about 0.39 of 1361).
SOLAR_VISIBLE_W_M2 = 530.0


def sun_az_el_rad(lat_rad: float, lon_rad: float, when_utc: dt.datetime) -> tuple[float, float]:
    """Sun azimuth (rad, from true north towards east) and apparent elevation (rad, refraction
    included) at geodetic ``lat_rad, lon_rad`` and the aware UTC datetime ``when_utc``."""
    import astral
    import astral.sun

    obs = astral.Observer(latitude=math.degrees(lat_rad), longitude=math.degrees(lon_rad), elevation=0.0)
    az = astral.sun.azimuth(obs, when_utc)
    el = astral.sun.elevation(obs, when_utc, with_refraction=True)
    return math.radians(az), math.radians(el)


def sun_vector_enu(az_rad: float, el_rad: float) -> np.ndarray:
    """(3,) unit vector towards the sun in local ENU axes."""
    ce = math.cos(el_rad)
    return np.array([ce * math.sin(az_rad), ce * math.cos(az_rad), math.sin(el_rad)])


def air_mass(el_rad: float) -> float:
    """Relative optical air mass at apparent elevation ``el_rad`` (Kasten & Young 1989); inf below -0.5 deg."""
    el_deg = math.degrees(el_rad)
    if el_deg < -0.5:
        return math.inf
    z_deg = 90.0 - el_deg
    return 1.0 / (math.cos(math.radians(z_deg)) + 0.50572 * (96.07995 - z_deg) ** -1.6364)


def clear_sky_irradiance(el_rad: float, turbidity: float) -> tuple[float, float]:
    """Direct normal and diffuse horizontal irradiance, relative to the top of the atmosphere.

    Parameters
    ----------
    el_rad : sun elevation, rad
    turbidity : zenith transmittance of the direct beam (0.3..1)

    Returns
    -------
    E_b, E_d : float (both 0 with the sun below the horizon)
    """
    m = air_mass(el_rad)
    if not math.isfinite(m) or el_rad <= 0.0:
        return 0.0, 0.0
    e_b = turbidity ** m
    e_d = math.sin(el_rad) * max(0.271 - 0.294 * e_b, 0.02)
    return e_b, e_d
