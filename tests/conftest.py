"""Shared fixtures: scenario truths are expensive, so they are built once per session."""

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


@pytest.fixture(scope="session", autouse=True)
def _frame_cache_in_tmp(tmp_path_factory):
    """``oins fly`` caches rendered frames (oins.render.cache): the tests' runs use a folder of
    their own session, never the user's ~/.cache (and runs of one session share it, as a sweep would)."""
    old = os.environ.get("OINS_FRAME_CACHE")
    os.environ["OINS_FRAME_CACHE"] = str(tmp_path_factory.mktemp("frame-cache"))
    yield
    if old is None:
        os.environ.pop("OINS_FRAME_CACHE", None)
    else:
        os.environ["OINS_FRAME_CACHE"] = old


@pytest.fixture(scope="session")
def seed_male():
    from oins.scenarios.schema import load_scenario

    return load_scenario("seed-male")


@pytest.fixture(scope="session")
def seed_male_truth(seed_male):
    """Whole seed-male route truth at 0.01 s (about 7 s to build)."""
    from oins.scenarios.trajectory import generate

    return generate(seed_male.route.spec())


@pytest.fixture(scope="session")
def demo_scenario():
    from oins.scenarios.schema import load_scenario

    return load_scenario("demo")


@pytest.fixture(scope="session")
def demo_truth(demo_scenario):
    from oins.scenarios.trajectory import generate

    return generate(demo_scenario.route.spec())


@pytest.fixture(scope="session")
def seed_male_truth_x2(seed_male):
    """Whole seed-male route truth sampled twice per 0.01 s step (for IMU increments; about 12 s)."""
    from oins.scenarios.trajectory import generate

    return generate(seed_male.route.spec(), oversample=2)


@pytest.fixture(scope="session")
def seed_male_ideal_imu(seed_male_truth_x2):
    """Ideal 100 Hz IMU increments of the whole seed-male route."""
    from oins.sensors.imu import simulate

    return simulate(seed_male_truth_x2, oversample=2)


@pytest.fixture(scope="session")
def gnss_seed_male_run():
    """(scenario, truth, measurements, SPP track) of seed-male, nominal errors, epochs every 10 s."""
    import dataclasses

    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate
    from oins.sensors.gnss.stage import rng_streams, simulate_scenario

    sc = load_scenario("seed-male")
    spec = dataclasses.replace(sc.route.spec(), time_step_s=0.1)
    truth = generate(spec)
    meas, track = simulate_scenario(sc, truth, rng_streams(sc.seed), epoch_step_s=10.0)
    return sc, truth, meas, track
