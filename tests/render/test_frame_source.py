"""The run's frames read by two producers (oins.scenarios.frame_source): the same bits as one
producer's, whether the frames are cached or rendered by the render thread and finished by
two chain threads; the waits summed; a render thread's failure raised in the loop."""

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


def _read_all(renderer, truth, times, producers):
    """Every frame of ``times`` read through a FrameSource (closed after), and the source."""
    src = FrameSource(renderer, truth, times, producers=producers)
    try:
        return [src.get(float(t)) for t in times], src
    finally:
        src.close()


def test_split_rendering_gives_the_frames_of_one_producer(cheap_toml, tmp_path):
    """Frames to render: one render thread, two chain threads; same bits as one producer that
    renders and finishes every frame itself, with and without a frame cache, written to the cache."""
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    sc = load_scenario(cheap_toml)
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=0.1), duration_s=4.0)
    times = np.arange(0.0, 3.5, 0.5)
    r = ScenarioRenderer(sc)  # no cache: every frame rendered
    try:
        want, _ = _read_all(r, truth, times, producers=1)
        got, split = _read_all(r, truth, times, producers=2)  # split: no cache, every frame to render
        assert split.render_busy_s > 0.0 and split.delivered == len(times)
    finally:
        r.close()
    rc = ScenarioRenderer(sc, frame_cache=tmp_path / "frames")
    try:
        got_cached, _ = _read_all(rc, truth, times, producers=2)
        assert rc.frame_cache.stats.written == len(times)  # written by the chain threads
        assert not rc.uncached_times(truth, times)
        got_warm, warm = _read_all(rc, truth, times, producers=2)  # every frame cached now: no render thread
        assert warm.render_busy_s == 0.0 and rc.frame_cache.stats.hits == len(times)
        for a, b in zip(got_warm, got_cached):
            np.testing.assert_array_equal(a.rgb, b.rgb)
    finally:
        rc.close()
    for a, b, c in zip(got, want, got_cached):
        assert a.t_s == b.t_s == c.t_s
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(c.rgb, b.rgb)
        assert a.exposure_s == b.exposure_s
    assert not any(th.name.startswith("oins-render") for th in threading.enumerate())


def test_render_thread_failure_reaches_the_loop(cached, monkeypatch):
    r, truth = cached
    times = np.arange(0.25, 2.0, 0.5)  # not cached: the render thread would render them

    def broken(self, *args, **kwargs):
        raise RuntimeError("GL lost")

    monkeypatch.setattr(ScenarioRenderer, "render_clean", broken)
    src = FrameSource(r, truth, times, producers=2, split=True)
    try:
        with pytest.raises(RuntimeError, match="GL lost"):
            src.get(float(times[0]))
    finally:
        src.close()
    assert not any(th.name.startswith("oins-render") for th in threading.enumerate())


def test_handoff_waits_for_its_frame_and_releases_on_close():
    from oins.errors import OinsError
    from oins.scenarios.frame_source import CleanHandoff

    h = CleanHandoff(capacity=1)
    rgb = np.zeros((2, 3, 3), np.uint8)
    got = []
    reader = threading.Thread(target=lambda: got.append(h.get("k", (2, 3), depth=False)))
    reader.start()
    assert h.put("k", rgb, np.ones((2, 3), np.float32))
    reader.join(5.0)
    assert not reader.is_alive() and got[0][0] is rgb and got[0][1] is None
    h = CleanHandoff(capacity=2)
    assert h.put("k", rgb, None) and h.put("k", rgb + 1, None)  # one key twice (a still camera)
    assert h.get("k", (2, 3), False)[0][0, 0, 0] == 0 and h.get("k", (2, 3), False)[0][0, 0, 0] == 1
    errors = []

    def wait_forever():
        try:
            h.get("never", (2, 3), False)
        except OinsError as exc:
            errors.append(exc)

    waiter = threading.Thread(target=wait_forever)
    waiter.start()
    h.close()
    waiter.join(5.0)
    assert not waiter.is_alive() and len(errors) == 1
    assert h.put("k", rgb, None) is False


def test_two_producers_unless_one_core_or_few_frames(cached, monkeypatch):
    r, truth = cached
    monkeypatch.setattr(frame_source, "_cores", lambda: 2)
    times = np.arange(0.0, 3.5, 0.5)
    assert producers_for(r, truth, times, depth=False) == 2
    assert producers_for(r, truth, times[:3], depth=False) == 1
    monkeypatch.setattr(frame_source, "_cores", lambda: 1)
    assert producers_for(r, truth, times, depth=False) == 1
