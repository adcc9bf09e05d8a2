"""Fixtures for the rendering tests: the demo scenario's renderer and a coarse truth, built once."""

import dataclasses

import pytest


@pytest.fixture(scope="session")
def demo_truth_coarse(demo_scenario):
    """Demo truth at 0.1 s (poses between samples are interpolated)."""
    from oins.scenarios.trajectory import generate

    return generate(dataclasses.replace(demo_scenario.route.spec(), time_step_s=0.1))


@pytest.fixture(scope="session")
def demo_renderer(demo_scenario):
    from oins.render.renderer import ScenarioRenderer

    r = ScenarioRenderer(demo_scenario)
    yield r
    r.close()


@pytest.fixture(scope="session")
def demo_raycaster(demo_renderer):
    from oins.terrain.raycast import TerrainRaycaster

    return TerrainRaycaster(demo_renderer.terrain)


@pytest.fixture(scope="session")
def demo_frame(demo_renderer, demo_truth_coarse):
    """The default terrain seen at t = 200 s of the demo (fields, forest, a river, a lake edge)."""
    return demo_renderer.render_time(demo_truth_coarse, 200.0)
