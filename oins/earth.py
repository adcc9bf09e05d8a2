"""Earth model: ellipsoids, radii of curvature, normal gravity, geodetic/ECEF/ENU.

All angles in radians, lengths in metres. Arrays broadcast (numpy).
The local-level frame ``n`` is ENU (x east, y north, z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from oins.errors import ValidationError

ARCSEC_TO_RAD = math.pi / (180.0 * 3600.0)
MAS_TO_RAD = ARCSEC_TO_RAD * 1e-3


@dataclass(frozen=True)
class Ellipsoid:
    """A reference ellipsoid with its geophysical constants.

    Attributes
    ----------
    name : str
    a_m : float
        Semi-major axis, m.
    f : float
        Flattening.
    gm_m3ps2 : float
        Geocentric gravitational constant, m^3/s^2.
    omega_ie_radps : float
        Earth rotation rate, rad/s.
    j2 : float
        Second zonal harmonic (unnormalised).
    """

    name: str
    a_m: float
    f: float
    gm_m3ps2: float
    omega_ie_radps: float
    j2: float
    b_m: float = field(init=False)
    e2: float = field(init=False)
    ep2: float = field(init=False)
    gamma_e_mps2: float = field(init=False)
    gamma_p_mps2: float = field(init=False)

    def __post_init__(self) -> None:
        b = self.a_m * (1.0 - self.f)
        e2 = self.f * (2.0 - self.f)
        ep2 = e2 / (1.0 - e2)
        object.__setattr__(self, "b_m", b)
        object.__setattr__(self, "e2", e2)
        object.__setattr__(self, "ep2", ep2)
        ge, gp = _level_ellipsoid_gravity(self.a_m, b, self.gm_m3ps2, self.omega_ie_radps)
        object.__setattr__(self, "gamma_e_mps2", ge)
        object.__setattr__(self, "gamma_p_mps2", gp)


def _level_ellipsoid_gravity(a: float, b: float, gm: float, omega: float) -> tuple[float, float]:
    """Normal gravity at equator and pole of a level ellipsoid (Moritz, Geodetic Reference System 1980)."""
    ep = math.sqrt(a * a - b * b) / b
    m = omega**2 * a**2 * b / gm
    q0 = 0.5 * ((1.0 + 3.0 / ep**2) * math.atan(ep) - 3.0 / ep)
    q0p = 3.0 * (1.0 + 1.0 / ep**2) * (1.0 - math.atan(ep) / ep) - 1.0
    gamma_e = gm / (a * b) * (1.0 - m - m * ep * q0p / (6.0 * q0))
    gamma_p = gm / (a * a) * (1.0 + m * ep * q0p / (3.0 * q0))
    return gamma_e, gamma_p


#: WGS-84 (NIMA TR8350.2).
WGS84 = Ellipsoid("WGS84", 6378137.0, 1.0 / 298.257223563, 3.986004418e14, 7.292115e-5, 1.082626683553e-3)
#: PZ-90.11 (ICD GLONASS 5.1 / PZ-90.11 reference document).
PZ90 = Ellipsoid("PZ90.11", 6378136.0, 1.0 / 298.25784, 3.986004418e14, 7.292115e-5, 1.08262575e-3)

ELLIPSOIDS = {"WGS84": WGS84, "PZ90.11": PZ90}


def get_ellipsoid(name: str) -> Ellipsoid:
    """Look an ellipsoid up by name (``"WGS84"`` or ``"PZ90.11"``)."""
    try:
        return ELLIPSOIDS[name]
    except KeyError:
        raise ValidationError("ellipsoid", f"one of {sorted(ELLIPSOIDS)}", name) from None


def radii_of_curvature(lat_rad, ellipsoid: Ellipsoid = WGS84):
    """Meridian (M) and prime-vertical (N) radii of curvature, m (seed eq 6).

    Returns
    -------
    m_m, n_m : ndarray
        Same shape as ``lat_rad``.
    """
    s2 = np.sin(lat_rad) ** 2
    w = np.sqrt(1.0 - ellipsoid.e2 * s2)
    n_m = ellipsoid.a_m / w
    m_m = ellipsoid.a_m * (1.0 - ellipsoid.e2) / w**3
    return m_m, n_m


def gravity_somigliana(lat_rad, h_m=0.0, ellipsoid: Ellipsoid = WGS84):
    """Normal gravity magnitude, m/s^2: Somigliana's closed form with the second-order height correction.

    Reference: NIMA TR8350.2 eq 4-1 and 4-3.
    """
    e = ellipsoid
    s2 = np.sin(lat_rad) ** 2
    k = (e.b_m * e.gamma_p_mps2) / (e.a_m * e.gamma_e_mps2) - 1.0
    g0 = e.gamma_e_mps2 * (1.0 + k * s2) / np.sqrt(1.0 - e.e2 * s2)
    m = e.omega_ie_radps**2 * e.a_m**2 * e.b_m / e.gm_m3ps2
    h = np.asarray(h_m, dtype=float)
    return g0 * (1.0 - 2.0 / e.a_m * (1.0 + e.f + m - 2.0 * e.f * s2) * h + 3.0 * h**2 / e.a_m**2)


#: Constants of the seed's eq 52 (as written there).
SEED_G_E_MPS2 = 9.78049
SEED_BETA = 0.0053171
SEED_BETA_1 = 71e-7
SEED_Q = 0.00346775


def gravity_seed(lat_rad, h_m=0.0, ellipsoid: Ellipsoid = PZ90):
    """Normal gravity magnitude by the seed's eq 52, m/s^2 (kept for fidelity to the source).

    Surface value exactly as written in the seed:
    ``g0 = g_e (1 + beta sin^2 B + beta_1 sin^2 2B)`` with its constants (note the ``+``:
    the classical Helmert form has ``-beta_1``; the difference is 7e-5 m/s^2 at 45 deg).
    The seed's height term for ``g_z`` is dimensionally inconsistent (it adds ``h/a``
    times a pure number to an acceleration and leaves out the free-air term), so the
    height dependence here is the first-order free-air ``g0 (1 - 2 h / a)``.
    """
    s = np.sin(lat_rad)
    s2b = np.sin(2.0 * np.asarray(lat_rad)) ** 2
    g0 = SEED_G_E_MPS2 * (1.0 + SEED_BETA * s**2 + SEED_BETA_1 * s2b)
    return g0 * (1.0 - 2.0 * np.asarray(h_m, dtype=float) / ellipsoid.a_m)


def geodetic_to_ecef(lat_rad, lon_rad, h_m, ellipsoid: Ellipsoid = WGS84):
    """Geodetic (lat, lon, h) to ECEF (x, y, z), m. Broadcasts; returns a tuple of arrays."""
    _, n_m = radii_of_curvature(lat_rad, ellipsoid)
    cl = np.cos(lat_rad)
    x = (n_m + h_m) * cl * np.cos(lon_rad)
    y = (n_m + h_m) * cl * np.sin(lon_rad)
    z = (n_m * (1.0 - ellipsoid.e2) + h_m) * np.sin(lat_rad)
    return x, y, z


def ecef_to_geodetic(x_m, y_m, z_m, ellipsoid: Ellipsoid = WGS84, iterations: int = 5):
    """ECEF to geodetic (lat_rad, lon_rad, h_m), exact at the poles.

    Fixed-point iteration on the latitude with ``atan2`` (Bowring's form), which converges
    to sub-millimetre in 3 iterations anywhere from the Earth's centre region to GNSS orbits.
    """
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    z = np.asarray(z_m, dtype=float)
    e2 = ellipsoid.e2
    a = ellipsoid.a_m
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    # Bowring's initial guess via the parametric latitude
    beta = np.arctan2(z * a, p * ellipsoid.b_m)
    lat = np.arctan2(z + ellipsoid.ep2 * ellipsoid.b_m * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
    for _ in range(iterations):
        beta = np.arctan2((1.0 - ellipsoid.f) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + ellipsoid.ep2 * ellipsoid.b_m * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
    s = np.sin(lat)
    h = p * np.cos(lat) + z * s - a * np.sqrt(1.0 - e2 * s * s)
    return lat, lon, h


def C_en(lat_rad, lon_rad):
    """Rotation matrix from ENU (n) to ECEF (e): ``v_e = C_en @ v_n``.

    Returns shape (3, 3) or (..., 3, 3) for array input.
    """
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    if all(type(x) is np.float64 for x in (sl, cl, so, co)):  # one point: the same matrix, without the stacking
        return np.array([[-so, -sl * co, cl * co], [co, -sl * so, cl * so], [0.0, cl, sl]])
    zero = np.zeros_like(np.asarray(sl, dtype=float))
    rows = [
        [-so, -sl * co, cl * co],
        [co, -sl * so, cl * so],
        [zero, cl, sl],
    ]
    return np.stack([np.stack(np.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def ecef_to_enu(x_m, y_m, z_m, lat0_rad, lon0_rad, h0_m, ellipsoid: Ellipsoid = WGS84):
    """ECEF point(s) to ENU coordinates about the origin (lat0, lon0, h0). Returns (e, n, u), m."""
    x0, y0, z0 = geodetic_to_ecef(lat0_rad, lon0_rad, h0_m, ellipsoid)
    d = np.stack(np.broadcast_arrays(np.asarray(x_m) - x0, np.asarray(y_m) - y0, np.asarray(z_m) - z0), axis=-1)
    enu = d @ C_en(lat0_rad, lon0_rad)  # row-vector form of C_ne @ d
    return enu[..., 0], enu[..., 1], enu[..., 2]


def enu_to_ecef(e_m, n_m, u_m, lat0_rad, lon0_rad, h0_m, ellipsoid: Ellipsoid = WGS84):
    """ENU coordinates about (lat0, lon0, h0) to ECEF (x, y, z), m."""
    x0, y0, z0 = geodetic_to_ecef(lat0_rad, lon0_rad, h0_m, ellipsoid)
    v = np.stack(np.broadcast_arrays(e_m, n_m, u_m), axis=-1)
    d = v @ C_en(lat0_rad, lon0_rad).T
    return x0 + d[..., 0], y0 + d[..., 1], z0 + d[..., 2]


def v_enu_to_ecef(v_n_mps, lat_rad, lon_rad):
    """Velocity (..., 3) in ENU to ECEF (seed eq 27)."""
    return np.einsum("...ij,...j->...i", C_en(lat_rad, lon_rad), v_n_mps)


def v_ecef_to_enu(v_e_mps, lat_rad, lon_rad):
    """Velocity (..., 3) in ECEF to ENU."""
    return np.einsum("...ji,...j->...i", C_en(lat_rad, lon_rad), v_e_mps)


def omega_ie_n(lat_rad, ellipsoid: Ellipsoid = WGS84):
    """Earth rate resolved in ENU, rad/s, shape (..., 3)."""
    w = ellipsoid.omega_ie_radps
    lat = np.asarray(lat_rad, dtype=float)
    return np.stack([np.zeros_like(lat), w * np.cos(lat), w * np.sin(lat)], axis=-1)


def omega_en_n(lat_rad, h_m, v_n_mps, ellipsoid: Ellipsoid = WGS84):
    """Transport rate (rotation of ENU over the ellipsoid) resolved in ENU, rad/s, shape (..., 3).

    ``v_n_mps`` is (..., 3) ENU velocity.
    """
    m_m, n_m = radii_of_curvature(lat_rad, ellipsoid)
    v = np.asarray(v_n_mps, dtype=float)
    ve, vn = v[..., 0], v[..., 1]
    return np.stack([-vn / (m_m + h_m), ve / (n_m + h_m), ve * np.tan(lat_rad) / (n_m + h_m)], axis=-1)


@dataclass(frozen=True)
class Helmert:
    """Seven-parameter Helmert transformation, coordinate-frame rotation convention.

    ``x_to = t + (1 + s) R x_from`` with ``R = [[1, rz, -ry], [-rz, 1, rx], [ry, -rx, 1]]``.
    """

    t_m: tuple[float, float, float]
    r_rad: tuple[float, float, float]
    scale: float

    def matrix(self) -> np.ndarray:
        rx, ry, rz = self.r_rad
        return (1.0 + self.scale) * np.array([[1.0, rz, -ry], [-rz, 1.0, rx], [ry, -rx, 1.0]])

    def apply(self, xyz_m) -> np.ndarray:
        """Transform points (..., 3) in metres."""
        return np.asarray(xyz_m, dtype=float) @ self.matrix().T + np.asarray(self.t_m)

    def inverse(self, xyz_m) -> np.ndarray:
        """Inverse transform of points (..., 3), exact (matrix inverse, not sign flip)."""
        return (np.asarray(xyz_m, dtype=float) - np.asarray(self.t_m)) @ np.linalg.inv(self.matrix()).T


#: PZ-90.11 -> WGS-84 (G1150), GOST 32453-2017 (Russian standard for GNSS coordinate systems):
#: dX=-0.013 m, dY=+0.106 m, dZ=+0.022 m, wx=-2.30 mas, wy=+3.54 mas, wz=-4.21 mas, m=-0.008 ppm.
PZ90_11_TO_WGS84 = Helmert(
    t_m=(-0.013, 0.106, 0.022),
    r_rad=(-2.30 * MAS_TO_RAD, 3.54 * MAS_TO_RAD, -4.21 * MAS_TO_RAD),
    scale=-0.008e-6,
)


def pz90_to_wgs84(xyz_m) -> np.ndarray:
    """ECEF points (..., 3) from PZ-90.11 to WGS-84, m."""
    return PZ90_11_TO_WGS84.apply(xyz_m)


def wgs84_to_pz90(xyz_m) -> np.ndarray:
    """ECEF points (..., 3) from WGS-84 to PZ-90.11, m."""
    return PZ90_11_TO_WGS84.inverse(xyz_m)
