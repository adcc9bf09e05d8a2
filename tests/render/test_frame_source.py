"""The run's frames read by two producers (oins.scenarios.frame_source): the same bits as one
producer's, the waits summed, two producers only when the frame cache holds every frame."""

import dataclasses
import threading

import numpy as np
import pytest

from oins.render.renderer import ScenarioRenderer
from oins.scenarios import frame_source
from oins.scenarios.frame_source import FrameSource, producers_for


@pytest.fixture(scope="module")
def cached(cheap_toml, tmp_path_factory):
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(cheap_toml)
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=4.0)
    r = ScenarioRenderer(sc, frame_cache=tmp_path_factory.mktemp("frames"))
    yield r, truth
    r.close()


def test_two_producers_give_the_frames_of_one(cached):
    r, truth = cached
    times = np.arange(0.0, 3.5, 0.5)
    ref = FrameSource(r, truth, times, producers=1)  # renders them into the cache, in order
    try:
        want = [ref.get(float(t)) for t in times]
    finally:
        ref.close()
    two = FrameSource(r, truth, times, producers=2)
    try:
        got = [two.get(float(t)) for t in times]
    finally:
        two.close()
    for a, b in zip(got, want):
        assert a.t_s == b.t_s
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.C_ec, b.C_ec)
    assert two.delivered == len(times) and two.waited_s >= 0.0
    assert not any(th.name == "oins-render-ahead" for th in threading.enumerate())


def test_two_producers_only_with_every_frame_cached(cached, monkeypatch):
    r, truth = cached
    monkeypatch.setattr(frame_source, "_cores", lambda: 2)
    cached_times = np.arange(0.0, 3.5, 0.5)
    for t in cached_times:
        r.render_time(truth, float(t), depth=False)
    assert producers_for(r, truth, cached_times, depth=False) == 2
    assert producers_for(r, truth, np.append(cached_times, 3.75), depth=False) == 1  # one frame to render
    monkeypatch.setattr(frame_source, "_cores", lambda: 1)
    assert producers_for(r, truth, cached_times, depth=False) == 1
