"""Earth model: closed forms, published vectors and pymap3d as the oracle."""

import math

import numpy as np
import pymap3d
import pytest

from oins import earth
from oins.earth import PZ90, WGS84

ELLS = [WGS84, PZ90]


def _pm_ell(ell):
    return pymap3d.Ellipsoid(ell.a_m, ell.b_m, name=ell.name)


def _random_points(rng, n=1000):
    lat = rng.uniform(-90, 90, n)
    lon = rng.uniform(-180, 180, n)
    h = rng.uniform(-400, 25000, n)
    # both poles and the antimeridian, exactly
    lat[:6] = [90, -90, 0, 0, 45, -45]
    lon[:6] = [0, 33, 180, -180, 180, -180]
    return lat, lon, h


@pytest.mark.parametrize("ell", ELLS, ids=lambda e: e.name)
def test_geodetic_to_ecef_matches_pymap3d(ell):
    lat, lon, h = _random_points(np.random.default_rng(1))
    x, y, z = earth.geodetic_to_ecef(np.radians(lat), np.radians(lon), h, ell)
    xr, yr, zr = pymap3d.geodetic2ecef(lat, lon, h, ell=_pm_ell(ell))
    assert np.max(np.abs(np.stack([x - xr, y - yr, z - zr]))) < 1e-3


@pytest.mark.parametrize("ell", ELLS, ids=lambda e: e.name)
def test_ecef_to_geodetic_round_trip_and_pymap3d(ell):
    lat, lon, h = _random_points(np.random.default_rng(2))
    x, y, z = earth.geodetic_to_ecef(np.radians(lat), np.radians(lon), h, ell)
    lat2, lon2, h2 = earth.ecef_to_geodetic(x, y, z, ell)
    # 1 mm on the ground: metres of latitude/longitude error
    assert np.max(np.abs(lat2 - np.radians(lat))) * ell.a_m < 1e-3
    dlon = np.angle(np.exp(1j * (lon2 - np.radians(lon))))
    assert np.max(np.abs(dlon * np.cos(np.radians(lat))) * ell.a_m) < 1e-3
    assert np.max(np.abs(h2 - h)) < 1e-3
    latr, lonr, hr = pymap3d.ecef2geodetic(x, y, z, ell=_pm_ell(ell))
    assert np.max(np.abs(np.degrees(lat2) - latr)) * math.radians(1) * ell.a_m < 1e-3
    assert np.max(np.abs(h2 - hr)) < 1e-3


def test_poles_exact():
    for sign in (1.0, -1.0):
        lat, lon, h = earth.ecef_to_geodetic(0.0, 0.0, sign * (WGS84.b_m + 1234.5), WGS84)
        assert lat == sign * math.pi / 2
        assert h == pytest.approx(1234.5, abs=1e-6)


def test_published_vectors():
    # pymap3d test suite
    x, y, z = earth.geodetic_to_ecef(math.radians(42), math.radians(-82), 200.0, WGS84)
    assert (x, y, z) == pytest.approx((660675.2518247, -4700948.68316, 4245737.66222), abs=1e-3)
    # GeographicLib CartConvert
    x, y, z = earth.geodetic_to_ecef(math.radians(33.3), math.radians(44.4), 6000.0, WGS84)
    assert (x, y, z) == pytest.approx((3816209.60, 3737108.55, 3485109.57), abs=0.01)
    # RTKLIB t_coord.c
    lat, lon, h = earth.ecef_to_geodetic(-3517319.7701, 4131667.9161, 3341265.1227, WGS84)
    assert math.degrees(lat) == pytest.approx(31.796021375, abs=1e-8)
    assert math.degrees(lon) == pytest.approx(130.40799917, abs=1e-8)
    assert h == pytest.approx(68.863206206, abs=1e-3)


def test_somigliana_reference_values():
    lat = np.radians([0.0, 90.0, 59.91])
    ref = np.array([9.780325335903892, 9.8321849378634, 9.81910618638375])
    assert np.max(np.abs(earth.gravity_somigliana(lat, 0.0, WGS84) - ref)) < 1e-9
    assert WGS84.gamma_e_mps2 == pytest.approx(9.7803253359, abs=1e-10)


def test_gravity_height_and_seed_form():
    g0 = earth.gravity_somigliana(math.radians(45), 0.0, WGS84)
    g4 = earth.gravity_somigliana(math.radians(45), 4000.0, WGS84)
    # free-air gradient about 3.086e-6 s^-2
    assert (g0 - g4) / 4000.0 == pytest.approx(3.086e-6, rel=0.01)
    # the seed's eq 52 is a different (older) formula: close, not equal
    gs = earth.gravity_seed(math.radians(45), 4000.0)
    assert abs(gs - earth.gravity_somigliana(math.radians(45), 4000.0, PZ90)) < 5e-4


def test_radii_of_curvature_closed_forms():
    for ell in ELLS:
        m0, n0 = earth.radii_of_curvature(0.0, ell)
        assert n0 == pytest.approx(ell.a_m, rel=1e-15)
        assert m0 == pytest.approx(ell.a_m * (1 - ell.e2), rel=1e-15)
        mp, npole = earth.radii_of_curvature(math.pi / 2, ell)
        assert mp == pytest.approx(ell.a_m**2 / ell.b_m, rel=1e-12)
        assert npole == pytest.approx(ell.a_m**2 / ell.b_m, rel=1e-12)


def test_meridian_radius_is_derivative_of_arc():
    # M = d(meridian arc)/d(lat): compare with the ECEF distance of two close latitudes
    lat = math.radians(45.0)
    d = 1e-6
    p1 = np.array(earth.geodetic_to_ecef(lat - d, 0.3, 0.0))
    p2 = np.array(earth.geodetic_to_ecef(lat + d, 0.3, 0.0))
    m, _ = earth.radii_of_curvature(lat)
    assert np.linalg.norm(p2 - p1) / (2 * d) == pytest.approx(m, rel=1e-9)


def test_enu_matches_pymap3d():
    rng = np.random.default_rng(3)
    lat0, lon0, h0 = 45.0, 45.0, 100.0
    e, n, u = rng.normal(0, 20000, (3, 50))
    x, y, z = earth.enu_to_ecef(e, n, u, math.radians(lat0), math.radians(lon0), h0)
    xr, yr, zr = pymap3d.enu2ecef(e, n, u, lat0, lon0, h0)
    assert np.max(np.abs(np.stack([x - xr, y - yr, z - zr]))) < 1e-6
    e2, n2, u2 = earth.ecef_to_enu(x, y, z, math.radians(lat0), math.radians(lon0), h0)
    assert np.max(np.abs(np.stack([e2 - e, n2 - n, u2 - u]))) < 1e-6


def test_C_en_orthonormal_and_velocity_round_trip():
    C = earth.C_en(np.radians([10.0, -70.0]), np.radians([20.0, 170.0]))
    assert C.shape == (2, 3, 3)
    assert np.allclose(C @ np.swapaxes(C, 1, 2), np.eye(3), atol=1e-15)
    assert np.allclose(np.linalg.det(C), 1.0)
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    lat, lon = np.radians([10.0, -70.0]), np.radians([20.0, 170.0])
    ve = earth.v_enu_to_ecef(v, lat, lon)
    assert np.allclose(earth.v_ecef_to_enu(ve, lat, lon), v, atol=1e-12)
    # the up vector is the ellipsoid normal
    up = C[0][:, 2]
    assert up == pytest.approx([math.cos(lat[0]) * math.cos(lon[0]), math.cos(lat[0]) * math.sin(lon[0]), math.sin(lat[0])])


def test_helmert_pz90_wgs84():
    p = np.array(earth.geodetic_to_ecef(math.radians(45), math.radians(45), 4000.0, PZ90))
    q = earth.pz90_to_wgs84(p)
    # the two frames agree to decimetres (GOST 32453-2017 parameters)
    assert 0.01 < np.linalg.norm(q - p) < 0.5
    assert np.allclose(earth.wgs84_to_pz90(q), p, atol=1e-6)


def test_rates():
    lat = math.radians(45)
    w = earth.omega_ie_n(lat)
    assert np.linalg.norm(w) == pytest.approx(WGS84.omega_ie_radps)
    assert w[0] == 0.0
    v = np.array([30.0, 0.0, 0.0])
    t = earth.omega_en_n(lat, 4000.0, v)
    _, n_m = earth.radii_of_curvature(lat)
    assert t == pytest.approx([0.0, 30.0 / (n_m + 4000.0), 30.0 * math.tan(lat) / (n_m + 4000.0)])


def test_unknown_ellipsoid():
    with pytest.raises(ValueError, match="ellipsoid"):
        earth.get_ellipsoid("GRS67")


def test_C_en_of_one_point_equals_its_row_of_an_array_call():
    # the scalar fast path builds the same matrix, bit for bit, as the broadcasting one
    rng = np.random.default_rng(4)
    lat, lon = rng.uniform(-1.6, 1.6, 200), rng.uniform(-3.2, 3.2, 200)
    lat[:3], lon[:3] = 0.0, -0.0
    many = earth.C_en(lat, lon)
    for k in range(len(lat)):
        one = earth.C_en(float(lat[k]), float(lon[k]))
        assert one.shape == (3, 3) and one.dtype == np.float64
        np.testing.assert_array_equal(one, many[k])
        np.testing.assert_array_equal(np.signbit(one), np.signbit(many[k]))
