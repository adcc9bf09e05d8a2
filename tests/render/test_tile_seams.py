"""Tile seams are watertight: no pixel of a frame over the terrain sees through between two tiles.

Before the tiles had skirts, 6 of the demo's first 121 frames (0..60 s, 2 Hz) had one pixel of
depth 0 (black) on a tile edge: neighbouring tiles share their edge vertices exactly in ECEF,
but each tile is drawn with its own float32 model matrix, so the two copies of an edge land a
few micro-pixels apart on screen, and a pixel centre that falls between them is covered by
neither triangle. The frames below are the six that showed it.
"""

import numpy as np
import pytest

#: Times (s) of the demo frames that had a one-pixel hole on a tile edge before the fix.
HOLE_TIMES_S = (2.0, 26.0, 38.0, 43.0, 58.0, 59.5)


@pytest.fixture(scope="module")
def demo_truth_60s(demo_scenario):
    from oins.scenarios.trajectory import generate

    return generate(demo_scenario.route.spec(), duration_s=61.0)


@pytest.mark.parametrize("t_s", HOLE_TIMES_S)
def test_no_pixel_sees_between_tiles(demo_renderer, demo_truth_60s, t_s):
    f = demo_renderer.render_time(demo_truth_60s, t_s)
    holes = np.argwhere(f.depth_m == 0)
    assert len(holes) == 0, f"t = {t_s} s: {len(holes)} pixels with depth 0 at (row, col) {holes[:5].tolist()}"
    # the pixels on the seams show ground, not the black background
    assert (f.rgb.max(axis=2) > 0).all()
