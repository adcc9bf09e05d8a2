"""GNSS fixtures (the seed-male receiver run, ``gnss_seed_male_run``, is in tests/conftest.py)."""

import dataclasses

import pytest


@pytest.fixture(scope="session")
def demo_truth_coarse():
    """The demo route (296 s) at a 0.1 s step."""
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario("demo")
    return generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1))
