"""Trajectory truth: route geometry, speed, bank, and self-consistency of the ideal IMU outputs."""

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic

from oins import earth
from oins.rotations import C_nb_from_euler, rotvec_from_dcm
from oins.scenarios import trajectory as T
from oins.scenarios.schema import parse_scenario


def _ecef(tr):
    return np.column_stack(earth.geodetic_to_ecef(tr.lat_rad, tr.lon_rad, tr.h_m, tr.ellipsoid))


def test_seed_male_turns_speed_bank_and_length(seed_male, seed_male_truth):
    spec = seed_male.route.spec()
    tr = seed_male_truth
    geod = Geodesic(spec.ellipsoid.a_m, spec.ellipsoid.f)
    legs = T.build_legs(spec)
    g = float(earth.gravity_somigliana(spec.waypoints_rad_m[0][0], 4000.0, spec.ellipsoid))
    expected = sum(leg.length_m for leg in legs)
    for k, leg in enumerate(legs[:-1]):
        radius, lead, miss = T.fly_by_geometry(leg.turn_rad, spec.speed_mps, spec.max_bank_rad,
                                               spec.max_roll_rate_radps, g)
        expected -= 2 * radius * math.tan(abs(leg.turn_rad) / 2) - radius * abs(leg.turn_rad)
        wp = spec.waypoints_rad_m[k + 1]
        near = slice(None, None, 10)
        d = np.array([
            geod.Inverse(math.degrees(wp[0]), math.degrees(wp[1]), math.degrees(a), math.degrees(b))["s12"]
            for a, b in zip(tr.lat_rad[near], tr.lon_rad[near])
        ])
        # passes the waypoint within its fly-by distance, close to the ideal circular miss
        assert d.min() < lead
        assert d.min() == pytest.approx(miss, rel=0.1)
    # ground speed constant (level route), bank within its limit
    vh = np.hypot(tr.v_n_mps[:, 0], tr.v_n_mps[:, 1])
    assert np.all(np.abs(vh - 110 / 3.6) < 0.01)
    assert np.degrees(np.abs(tr.roll_rad)).max() <= 15.0 + 1e-9
    # roll rate bounded
    assert np.abs(np.diff(tr.roll_rad)).max() / spec.time_step_s <= spec.max_roll_rate_radps + 1e-9
    # total length: sum of geodesic legs minus the fly-by cut-offs
    assert tr.distance_m() == pytest.approx(expected, rel=1e-3)
    # ends at the last waypoint
    last = spec.waypoints_rad_m[-1]
    end = geod.Inverse(math.degrees(last[0]), math.degrees(last[1]), math.degrees(tr.lat_rad[-1]),
                       math.degrees(tr.lon_rad[-1]))["s12"]
    assert end < 2 * spec.speed_mps * spec.time_step_s * 10
    # the seed's figures: about 200 km, 1.9 h
    assert 195e3 < tr.distance_m() < 210e3 and 1.7 < tr.t_s[-1] / 3600 < 2.0


def test_velocity_is_derivative_of_position(seed_male_truth):
    tr = seed_male_truth.slice(200_000, 250_000)  # the first turn and straight flight around it
    p = _ecef(tr)
    dt = tr.t_s[1] - tr.t_s[0]
    v_e = (p[2:] - p[:-2]) / (2 * dt)
    v_n = earth.v_ecef_to_enu(v_e, tr.lat_rad[1:-1], tr.lon_rad[1:-1])
    assert np.max(np.abs(v_n - tr.v_n_mps[1:-1])) < 1e-3


#: Half-width (steps) of the finite-difference stencils of :func:`_reconstruct`.
FD_HALF = 3


def _reconstruct(tr, spec):
    """Specific force and angular rate from finite differences of velocity and attitude.

    Central differences over +-dt, +-2 dt and +-3 dt combined by Richardson extrapolation
    (weights 3/2, -3/5, 1/10: the h^2 and h^4 terms cancel); the attitude rate from the
    rotation vector of C(t-h)^T C(t+h), independent of Euler rates.
    Returns values at samples FD_HALF..N-1-FD_HALF.
    """
    dt = spec.time_step_s
    C = C_nb_from_euler(tr.roll_rad, tr.pitch_rad, tr.heading_rad)
    n, m = len(tr), FD_HALF

    def w_nb(k):  # central estimate at samples m..n-1-m with half-width k steps
        a, b = C[m - k:n - m - k], C[m + k:n - m + k]
        return rotvec_from_dcm(np.einsum("kji,kjl->kil", a, b)) / (2 * k * dt)

    def dv(k):
        return (tr.v_n_mps[m + k:n - m + k] - tr.v_n_mps[m - k:n - m - k]) / (2 * k * dt)

    weights = (1.5, -0.6, 0.1)
    w_nb_b = sum(w * w_nb(k) for k, w in enumerate(weights, 1))
    dv_n = sum(w * dv(k) for k, w in enumerate(weights, 1))
    mid = slice(m, n - m)
    lat, h, v = tr.lat_rad[mid], tr.h_m[mid], tr.v_n_mps[mid]
    w_ie = earth.omega_ie_n(lat, tr.ellipsoid)
    w_en = earth.omega_en_n(lat, h, v, tr.ellipsoid)
    w_ib_b = w_nb_b + np.einsum("kji,kj->ki", C[mid], w_ie + w_en)
    f_n = dv_n + np.cross(2 * w_ie + w_en, v)
    f_n[:, 2] += earth.gravity_somigliana(lat, h, tr.ellipsoid)
    f_b = np.einsum("kji,kj->ki", C[mid], f_n)
    return f_b, w_ib_b


def _smooth(tr, spec):
    """Samples FD_HALF..N-1-FD_HALF whose stencil does not straddle a guidance tick (the
    rates are C1 there: the blends of two holds meet with a jump of the second derivative)."""
    every = max(1, int(round(1.0 / (spec.guidance_rate_hz * spec.time_step_s))))
    r = np.arange(len(tr)) % every
    return ((r >= FD_HALF) & (r <= every - FD_HALF))[FD_HALF:-FD_HALF]


def test_imu_outputs_match_finite_differences(seed_male, seed_male_truth):
    spec = seed_male.route.spec()
    tr = seed_male_truth.slice(200_000, 250_000)
    f_b, w_ib_b = _reconstruct(tr, spec)
    # stencils that straddle a guidance tick are left out
    ok = _smooth(tr, spec)
    assert np.max(np.abs(f_b - tr.f_ib_b_mps2[FD_HALF:-FD_HALF])[ok]) < 1e-6
    assert np.max(np.abs(w_ib_b - tr.omega_ib_b_radps[FD_HALF:-FD_HALF])[ok]) < 1e-9
    # closed form, straight and level: f_up = g - Eotvos (2 Omega cos(lat) v_E + v_E^2/(N+h) + v_N^2/(M+h))
    lat0, h0 = tr.lat_rad[0], tr.h_m[0]
    g = earth.gravity_somigliana(lat0, h0, tr.ellipsoid)
    m_m, n_m = earth.radii_of_curvature(lat0, tr.ellipsoid)
    ve, vn = tr.v_n_mps[0, :2]
    eotvos = 2 * tr.ellipsoid.omega_ie_radps * math.cos(lat0) * ve + ve**2 / (n_m + h0) + vn**2 / (m_m + h0)
    assert tr.f_ib_b_mps2[0, 2] == pytest.approx(g - eotvos, abs=1e-12)
    # steady 15 deg turn: f_z = g / cos(15 deg) to the Eotvos term
    steady = np.abs(np.degrees(tr.roll_rad)) > 14.999
    assert np.any(steady)
    assert np.allclose(tr.f_ib_b_mps2[steady, 2], g / math.cos(math.radians(15)), rtol=1e-3)
    # coordinated: lateral specific force only from Earth-rate terms (a few mm/s^2)
    assert np.max(np.abs(tr.f_ib_b_mps2[:, 0])) < 0.01


def _climb_scenario():
    return parse_scenario({
        "name": "climb",
        "route": {
            "ground_speed_mps": 40.0, "max_pitch_deg": 5.0, "max_pitch_rate_deg_s": 1.0,
            "waypoints": [
                {"lat_deg": 10.0, "lon_deg": 20.0, "h_m": 1000.0},
                {"lat_deg": 10.2, "lon_deg": 20.0, "h_m": 2000.0},
            ],
        },
    })


def test_climb_pitch_limit_and_consistency():
    sc = _climb_scenario()
    spec = sc.route.spec()
    tr = T.generate(spec)
    assert np.degrees(np.abs(tr.pitch_rad)).max() <= 5.0 + 1e-9
    assert tr.h_m[-1] == pytest.approx(2000.0, abs=5.0)
    # total speed constant; horizontal speed follows the pitch
    speed = np.linalg.norm(tr.v_n_mps, axis=1)
    assert np.allclose(speed, 40.0, atol=1e-9)
    assert np.allclose(np.hypot(tr.v_n_mps[:, 0], tr.v_n_mps[:, 1]), 40.0 * np.cos(tr.pitch_rad), atol=1e-9)
    f_b, w_ib_b = _reconstruct(tr, spec)
    ok = _smooth(tr, spec)
    assert np.max(np.abs(f_b - tr.f_ib_b_mps2[FD_HALF:-FD_HALF])[ok]) < 1e-6
    assert np.max(np.abs(w_ib_b - tr.omega_ib_b_radps[FD_HALF:-FD_HALF])[ok]) < 1e-9


def test_duration_truncates_and_is_deterministic(demo_scenario):
    spec = demo_scenario.route.spec()
    a = T.generate(spec, duration_s=30.0)
    b = T.generate(spec, duration_s=30.0)
    assert a.t_s[-1] == pytest.approx(30.0)
    assert np.array_equal(a.table(), b.table())
    with pytest.raises(ValueError, match="duration"):
        T.generate(spec, duration_s=-1.0)
