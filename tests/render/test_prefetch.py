"""Frames rendered ahead in a thread (oins.render.prefetch): the same bits as frames rendered in
the loop, frames not asked for skipped, the producer's errors raised in the consumer."""

import dataclasses
import threading

import numpy as np
import pytest

from oins.errors import OinsError
from oins.render.prefetch import FramePrefetcher
from oins.render.renderer import ScenarioRenderer


@pytest.fixture(scope="module")
def cheap(cheap_toml):
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(cheap_toml)
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=6.0)
    r = ScenarioRenderer(sc)
    yield r, truth
    r.close()


def test_frames_rendered_ahead_are_the_frames_rendered_in_the_loop(cheap):
    r, truth = cheap
    times = np.arange(0.0, 5.0, 0.5)
    pf = FramePrefetcher(r, truth, times, depth=True, ahead=2)
    try:
        for t in times[::2]:  # every other frame asked for: the others are skipped
            got = pf.get(float(t))
            ref = r.render_time(truth, float(t), depth=True)
            assert got.t_s == ref.t_s
            np.testing.assert_array_equal(got.rgb, ref.rgb)
            np.testing.assert_array_equal(got.depth_m, ref.depth_m)
            np.testing.assert_array_equal(got.C_ec, ref.C_ec)
        with pytest.raises(OinsError, match="no frame rendered for t = 8.250 s"):
            pf.get(8.25)
    finally:
        pf.close()
    assert not any(th.name == "oins-render-ahead" for th in threading.enumerate())


def test_an_error_of_the_producer_is_raised_by_get(cheap):
    r, truth = cheap

    class Broken:
        def clone(self):
            raise RuntimeError("no GL context")

    pf = FramePrefetcher(Broken(), truth, [0.0, 0.5])
    try:
        with pytest.raises(RuntimeError, match="no GL context"):
            pf.get(0.0)
    finally:
        pf.close()


def test_close_stops_a_producer_that_is_waiting_for_room(cheap):
    r, truth = cheap
    pf = FramePrefetcher(r, truth, np.arange(0.0, 5.0, 0.5), ahead=1)
    pf.get(0.0)
    pf.close()  # the producer was blocked on the full queue: it must not hang
    assert not any(th.name == "oins-render-ahead" for th in threading.enumerate())
