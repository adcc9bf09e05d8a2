"""Barometric altimeter: ISA closed forms, the classic temperature and QNH errors, noise, stage."""

import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from oins.errors import ScenarioError
from oins.io import read_csv
from oins.scenarios.runner import fly
from oins.scenarios.schema import parse_scenario
from oins.sensors import baro


def test_isa_table_values():
    # ICAO standard atmosphere: 101325 Pa at 0 m, 61640 Pa at 4000 m, 26436 Pa at 10000 m
    assert baro.pressure_pa(0.0) == pytest.approx(101325.0, abs=1e-9)
    assert baro.pressure_pa(4000.0) == pytest.approx(61640.2, abs=2.0)
    assert baro.pressure_pa(10000.0) == pytest.approx(26436.3, abs=5.0)
    assert baro.ISA_EXPONENT == pytest.approx(5.2559, abs=1e-3)
    with pytest.raises(ValueError, match="tropopause"):
        baro.pressure_pa(12000.0)


def test_round_trip_and_closed_form_errors():
    h = np.linspace(0.0, 9000.0, 31)
    assert np.allclose(baro.pressure_altitude_m(baro.pressure_pa(h)), h, atol=1e-8)
    # warm day, exact QNH: indicated = h T0 / (T0 + dT) exactly (reads low)
    dT = 15.0
    ind = baro.pressure_altitude_m(baro.pressure_pa(h, dT, 100000.0), 100000.0)
    assert np.allclose(ind, h * baro.ISA_T0_K / (baro.ISA_T0_K + dT), atol=1e-8)
    # wrong altimeter setting by +1 hPa reads dp / (rho0 g) = 8.3 m high near sea level (~27 ft/hPa)
    rho0 = baro.ISA_P0_PA * baro.M_AIR_KGPMOL / (baro.R_GAS * baro.ISA_T0_K)
    assert rho0 == pytest.approx(1.225, abs=1e-3)
    assert baro.pressure_altitude_m(baro.ISA_P0_PA, baro.ISA_P0_PA + 100.0) == pytest.approx(
        100.0 / (rho0 * baro.G0_MPS2), rel=2e-3)


def test_noise_maps_through_the_pressure_gradient():
    cfg = baro.BaroConfig(noise_pa=3.0, drift_sigma_pa=0.0, temperature_offset_k=0.0, rate_hz=50.0)
    t = np.linspace(0.0, 200.0, 2001)
    d = baro.simulate(t, np.full_like(t, 4000.0), cfg, np.random.default_rng(5))
    assert len(d.t_s) == 10001
    rho = baro.pressure_pa(4000.0) * baro.M_AIR_KGPMOL / (baro.R_GAS * (baro.ISA_T0_K - baro.ISA_LAPSE_KPM * 4000.0))
    expected = 3.0 / (rho * baro.G0_MPS2)  # dh = -dp / (rho g)
    assert np.std(d.h_baro_m - 4000.0) == pytest.approx(expected, rel=0.05)
    assert abs(np.mean(d.h_baro_m - 4000.0)) < 4 * expected / np.sqrt(len(d.t_s))
    # held values are the latest sample at or before the time
    assert d.held_at([0.0, 0.019, 0.02])[2] == d.h_baro_m[1]
    assert d.held_at([0.019])[0] == d.h_baro_m[0]
    with pytest.raises(ValueError, match="t_s"):
        baro.simulate(t, t[:-1], cfg, np.random.default_rng(0))


def _demo(**sections):
    data = tomllib.loads(resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text())
    for k in ("gnss", "faults", "camera", "terrain", "vision"):
        data.pop(k, None)
    data.update(sections)
    return data


def test_baro_damped_inertial_stage(tmp_path):
    # ideal IMU: the height error is the baro's, low-passed by the damping loop (with an
    # accelerometer bias b the 2nd-order loop would add its steady error b / w^2)
    sc = parse_scenario(_demo(imu={"grade": "ideal", "vertical": "baro"},
                              baro={"temperature_offset_k": 0.0, "drift_sigma_pa": 5.0, "qnh_error_pa": 100.0}))
    m = fly(sc, tmp_path / "a", duration_s=200.0)
    assert m["free_inertial"]["vertical"] == "baro"
    b = m["baro"]
    assert b["samples"] == 200 * 25 + 1
    # a 1 hPa QNH error reads dp / (rho g) ~ 7 m high at 4000 m
    assert 5.0 < b["height_error_mean_m"] < 9.0
    cols, tab = read_csv(tmp_path / "a" / "free_inertial.csv")
    up = tab[:, cols.index("up_error_m")]
    # the damped channel starts at the true height and is pulled towards the baro's offset:
    # the loop's step response (k1 s + k2) / (s^2 + k1 s + k2), w 0.01 rad/s, zeta 0.7,
    # is 1.222 at t = 200 s (integrated separately, with the 2 g / R instability term)
    assert up[0] == 0.0
    assert up[-1] == pytest.approx(1.222 * b["height_error_mean_m"], rel=0.1)
    # reproducible
    fly(sc, tmp_path / "b", duration_s=200.0)
    assert (tmp_path / "a" / "baro.parquet").read_bytes() == (tmp_path / "b" / "baro.parquet").read_bytes()
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["baro"] == b


def test_bad_baro_key():
    with pytest.raises(ScenarioError, match="baro.noise_pa"):
        parse_scenario(_demo(baro={"noise_pa": -1.0}))
    with pytest.raises(ScenarioError, match="baro.colour"):
        parse_scenario(_demo(baro={"colour": 1}))
