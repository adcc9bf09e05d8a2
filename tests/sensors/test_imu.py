"""IMU model: increments against closed-form integrals, error terms, statistics, presets, bad inputs."""

import math

import numpy as np
import pytest

from oins.errors import InputError, ScenarioError, ValidationError
from oins.scenarios.schema import load_scenario, parse_scenario
from oins.sensors import imu


def _synthetic(n=2001, h=0.005):
    """Rates with a known integral: w(t) = a + b t + c sin(t) per axis."""
    t = np.arange(n) * h
    a, b, c = np.array([0.1, -0.2, 0.3]), np.array([0.01, 0.02, -0.03]), np.array([0.5, 0.0, -0.5])
    w = a + b * t[:, None] + c * np.sin(t)[:, None]

    def integ(t0, t1):
        t0, t1 = t0[:, None], t1[:, None]
        return a * (t1 - t0) + 0.5 * b * (t1**2 - t0**2) + c * (np.cos(t0) - np.cos(t1))

    return t, w, integ


def test_simpson_increments_match_closed_form():
    t, w, integ = _synthetic()
    edges, dth, dv = imu.integrate_rates(t, w, 2 * w, oversample=2)
    assert len(edges) == 1001 and dth.shape == (1000, 3)
    exact = integ(edges[:-1], edges[1:])
    # Simpson error: T^5/2880 max|w| per interval (w = c sin t), plus round-off
    # (the midpoint rule's T^3/24 max|w''| = 2e-8 would fail it)
    tol = 0.01**5 / 2880 * 0.5 * 1.01 + 1e-17
    np.testing.assert_allclose(dth, exact, rtol=0, atol=tol)
    np.testing.assert_allclose(dv, 2 * exact, rtol=0, atol=2 * tol)
    # decimation sums the intervals
    e2, d2, _ = imu.integrate_rates(t, w, w, oversample=2, decimation=5)
    np.testing.assert_allclose(d2, dth.reshape(200, 5, 3).sum(axis=1), rtol=1e-13)
    assert np.allclose(e2, edges[::5])


def test_trapezoid_without_oversampling_and_jumps():
    t = np.arange(11) * 0.01
    w = np.zeros((11, 3))
    w[5:, 0] = 1.0  # a step at node 5, held over the interval that follows
    _, d1, _ = imu.integrate_rates(t, w, w, oversample=1)
    assert d1[4, 0] == pytest.approx(0.005)  # trapezoid sees half the jump: the documented error
    assert d1[5, 0] == pytest.approx(0.01)


def test_errors_bias_scale_misalignment():
    t = np.arange(101) * 0.01
    dth = np.tile([1e-3, 2e-3, -1e-3], (100, 1))
    dv = np.tile([0.0, 0.0, 0.098], (100, 1))
    e = imu.ImuErrors(gyro_bias_radps=[1e-5, 0, 0], gyro_scale=[0, 1e-3, 0], accel_bias_mps2=[0, 0, 0.01],
                      accel_misalignment_rad=[1e-3, 0, 0])
    d = imu.apply_errors(t, dth, dv, e)
    np.testing.assert_allclose(d.dtheta_rad[:, 0], 1e-3 + 1e-7, rtol=1e-12)
    np.testing.assert_allclose(d.dtheta_rad[:, 1], 2e-3 * 1.001, rtol=1e-12)
    np.testing.assert_allclose(d.dtheta_rad[:, 2], -1e-3, rtol=1e-12)
    # (I + [m x]) f with m = [1e-3, 0, 0] and f = [0, 0, g]: y -> -1e-3 * 0.098
    np.testing.assert_allclose(d.dv_mps[:, 1], -1e-3 * 0.098, rtol=1e-12)
    np.testing.assert_allclose(d.dv_mps[:, 2], 0.098 + 1e-4, rtol=1e-12)


def test_white_noise_and_gauss_markov_statistics():
    n = 200000
    T = 0.01
    t = np.arange(n + 1) * T
    zero = np.zeros((n, 3))
    e = imu.ImuErrors(gyro_arw_rad_sqrts=[1e-4, 2e-4, 3e-4], accel_gm_sigma_mps2=[1e-3, 1e-3, 1e-3],
                      accel_gm_tau_s=[10.0, 10.0, 10.0])
    d = imu.apply_errors(t, zero, zero, e, np.random.default_rng(5))
    sd = d.dtheta_rad.std(axis=0)
    np.testing.assert_allclose(sd, np.array([1e-4, 2e-4, 3e-4]) * math.sqrt(T), rtol=0.01)
    b = d.dv_mps[:, 0] / T  # the Gauss-Markov bias itself
    assert b.std() == pytest.approx(1e-3, rel=0.1)
    lag = int(10.0 / T)
    rho = np.corrcoef(b[:-lag], b[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.1)
    with pytest.raises(ValidationError):
        imu.apply_errors(t, zero, zero, e)  # random terms need a generator
    # same seed -> bit-identical
    d2 = imu.apply_errors(t, zero, zero, e, np.random.default_rng(5))
    assert np.array_equal(d.dtheta_rad, d2.dtheta_rad) and np.array_equal(d.dv_mps, d2.dv_mps)


def test_grade_presets_units():
    g = imu.GRADES
    assert g["tactical"].gyro_bias_radps[0] == pytest.approx(math.radians(1.0) / 3600)
    assert g["tactical"].accel_bias_mps2[2] == pytest.approx(9.80665e-3)
    assert g["navigation"].gyro_bias_radps[1] == pytest.approx(math.radians(0.01) / 3600)
    assert g["mems"].gyro_bias_radps[2] == pytest.approx(math.radians(10.0) / 3600)
    assert g["mems"].accel_bias_mps2[0] == pytest.approx(5 * 9.80665e-3)
    ideal = imu.draw_errors("ideal", np.random.default_rng(0))
    for f in ("gyro_bias_radps", "gyro_scale", "accel_bias_mps2", "accel_scale", "gyro_arw_rad_sqrts"):
        assert not np.any(getattr(ideal, f))
    one = imu.draw_errors("tactical", None)
    np.testing.assert_array_equal(one.gyro_bias_radps, g["tactical"].gyro_bias_radps)


def test_scenario_section_and_overrides(demo_scenario):
    assert demo_scenario.imu is not None and demo_scenario.imu.grade == "tactical"
    assert load_scenario("seed-male").imu.grade == "tactical"
    data = demo_scenario.model_dump(mode="json")
    data["imu"] = {"grade": "mems", "gyro_bias_deg_h": [1.0, -2.0, 3.0], "accel_vrw_mps_sqrth": [0.2, 0.2, 0.2],
                   "initial_heading_error_deg": 0.5, "rate_hz": 50.0}
    sc = parse_scenario(data, "test")
    e = sc.imu.errors(np.random.default_rng(1))
    np.testing.assert_allclose(e.gyro_bias_radps, np.radians([1.0, -2.0, 3.0]) / 3600)
    np.testing.assert_allclose(e.accel_vrw_mps_sqrts, 0.2 / 60)
    assert sc.imu.initial_attitude_error_rad()[2] == pytest.approx(math.radians(0.5))
    assert sc.imu.decimation(0.01) == 2
    data["imu"] = {"grade": "consumer"}
    with pytest.raises(ScenarioError, match="imu.grade"):
        parse_scenario(data, "test")
    data["imu"] = {"gyro_bias_deg_h": [1.0, 2.0]}
    with pytest.raises(ScenarioError, match="gyro_bias_deg_h"):
        parse_scenario(data, "test")
    data["imu"] = {"oversample": 3}
    with pytest.raises(ScenarioError, match="oversample"):
        parse_scenario(data, "test")
    data["imu"] = {"rate_hz": 30.0}  # not 100 Hz / integer: refused when the scenario loads
    with pytest.raises(ScenarioError, match="imu.rate_hz"):
        parse_scenario(data, "test")


def test_demo_ideal_increments_are_exact_integrals(demo_scenario):
    """Ideal increments equal the truth's change of attitude (closed loop check on the demo turn)."""
    from oins.scenarios.trajectory import generate

    tr = generate(demo_scenario.route.spec(), oversample=2)
    d = imu.simulate(tr, oversample=2)
    assert len(d) == (len(tr) - 1) // 2
    np.testing.assert_allclose(d.t_s, tr.t_s[::2])
    # sum of increments ~ integral of the rates (trapezoid on the fine samples, away from jumps)
    assert np.allclose(d.dv_mps.sum(axis=0), np.trapezoid(tr.f_ib_b_mps2, tr.t_s, axis=0), rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("case", ["nan", "time", "shape", "inf_time"])
def test_bad_inputs_name_the_sample(case):
    t = np.arange(11) * 0.01
    w = np.zeros((11, 3))
    f = np.zeros((11, 3))
    if case == "nan":
        w[7, 2] = np.nan
        with pytest.raises(InputError, match=r"omega_ib_b_radps is not finite at sample 7"):
            imu.integrate_rates(t, w, f)
    elif case == "time":
        t[6] = t[5]
        with pytest.raises(InputError, match=r"not strictly increasing at sample 6"):
            imu.integrate_rates(t, w, f)
    elif case == "shape":
        with pytest.raises(InputError, match=r"shape \(11, 3\)"):
            imu.integrate_rates(t, w[:, :2], f)
        with pytest.raises(InputError, match=r"dv_mps must have shape \(10, 3\)"):
            imu.ImuData(t, np.zeros((10, 3)), np.zeros((9, 3)))
    else:
        t[3] = np.inf
        with pytest.raises(InputError, match=r"t_s is not finite at sample 3"):
            imu.integrate_rates(t, w, f)
    with pytest.raises(ValidationError):
        imu.integrate_rates(np.arange(11) * 0.01, np.zeros((11, 3)), np.zeros((11, 3)), oversample=3)


def test_alignment_errors_drawn_per_seed_have_the_configured_statistics():
    """``initial_attitude_sigma_deg``: fixed part + N(0, sigma^2) per seed. 2000 seeds: the
    sample mean within 4 standard errors of the fixed part, the sample sigma within 10 %
    (its standard error is 1.6 %); the same stream gives the same draw (the inertial stage and
    the filter start from one realization)."""
    from oins.scenarios.runner import RunContext
    from oins.sensors.imu_config import ImuSection

    cfg = ImuSection(initial_heading_error_deg=0.1, initial_attitude_sigma_deg=(0.02, 0.03, 0.3))
    draws = np.degrees([cfg.initial_attitude_error_rad(np.random.default_rng([s, 7])) for s in range(2000)])
    sig = np.array([0.02, 0.03, 0.3])
    assert np.all(np.abs(draws.mean(axis=0) - [0.0, 0.0, 0.1]) < 4 * sig / math.sqrt(2000))
    assert np.all(np.abs(draws.std(axis=0) / sig - 1.0) < 0.1)
    ctx = RunContext(scenario=None, seed=5, out_dir=None)
    assert cfg.initial_attitude_error_rad(ctx.rng("imu.alignment")) == cfg.initial_attitude_error_rad(
        ctx.rng("imu.alignment"))
    assert ImuSection(initial_heading_error_deg=0.1).initial_attitude_error_rad(ctx.rng("imu.alignment")) == (
        0.0, 0.0, math.radians(0.1))
    np.testing.assert_allclose(np.degrees(cfg.initial_attitude_sigma_rad()), np.hypot([0, 0, 0.1], sig))


@pytest.mark.parametrize("name", ["demo", "demo-outage"])
def test_consistency_scenarios_draw_the_alignment_from_the_filters_prior(name):
    """The demo and demo-outage are the 20-seed NEES scenarios: their simulated alignment errors
    must be a sample of the prior the filter starts from (tilt, tilt, heading one-sigma; no fixed
    part), or the attitude NEES measures the mismatch (exact alignment against a 0.3 deg heading
    prior read 1.96, below the 20-run bound 2.02, on demo-outage at ca3e460)."""
    from oins.scenarios.schema import load_scenario

    sc = load_scenario(name)
    tilt, head = sc.filter.initial_tilt_sigma_deg, sc.filter.initial_heading_sigma_deg
    assert (sc.imu.initial_roll_error_deg, sc.imu.initial_pitch_error_deg, sc.imu.initial_heading_error_deg) == (0, 0, 0)
    assert tuple(sc.imu.initial_attitude_sigma_deg) == (tilt, tilt, head)
