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


#: A scenario that renders fast: a 160 x 120 camera over coarse tiles (4 km, 64 m texels).
CHEAP = """
name = "cheap"
seed = 4
[route]
ground_speed_kmh = 110.0
waypoints = [ { lat_deg = 45.0, lon_deg = 45.0, h_m = 4000.0 }, { lat_deg = 45.02, lon_deg = 45.0, h_m = 4000.0 } ]
[terrain]
tile_size_m = 4096.0
texel_m = 64.0
mesh_spacing_m = 512.0
[camera]
width_px = 160
height_px = 120
preview_frames = 2
"""


@pytest.fixture(scope="module")
def cheap_toml(tmp_path_factory):
    """:data:`CHEAP` as a file."""
    p = tmp_path_factory.mktemp("sc") / "cheap.toml"
    p.write_text(CHEAP)
    return p
