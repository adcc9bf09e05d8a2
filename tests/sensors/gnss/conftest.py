"""GNSS fixtures: a coarse seed-male truth (0.1 s step) and its receiver run every 10 s."""

import dataclasses

import pytest


@pytest.fixture(scope="session")
def gnss_seed_male_run():
    """(scenario, truth, measurements, SPP track) of seed-male, nominal errors, epochs every 10 s."""
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate
    from oins.sensors.gnss.stage import rng_streams, simulate_scenario

    sc = load_scenario("seed-male")
    spec = dataclasses.replace(sc.route.spec(), time_step_s=0.1)
    truth = generate(spec)
    meas, track = simulate_scenario(sc, truth, rng_streams(sc.seed), epoch_step_s=10.0)
    return sc, truth, meas, track


@pytest.fixture(scope="session")
def demo_truth_coarse():
    """The demo route (296 s) at a 0.1 s step."""
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario("demo")
    return generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1))
