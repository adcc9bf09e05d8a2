"""The run's camera frames, read ahead by producer threads.

A frame is made in two parts: the clean render (OpenGL through pyrender, or a read from the
frame cache: ``ScenarioRenderer.render_clean``), then the air and sensor chain (haze, motion
blur, vignetting, exposure and noise, about 60-85 ms of numpy and OpenCV a 640 x 480 frame on
the 2-core test machine). The loop needs less than that per frame, so one producer doing both
makes the loop wait. :class:`FrameSource` therefore splits the work:

* **every frame cached**: ``producers`` :class:`~oins.render.prefetch.FramePrefetcher` threads,
  frame ``k`` to producer ``k mod producers``, each decoding its cached render and applying the
  chain;
* **frames to render** (a cold cache, or none): one *render thread* makes the clean renders in
  time order (the one OpenGL context that holds tiles, so the tiles are uploaded once; llvmpipe
  spreads its rasterizing over the cores itself) and hands them over in memory to
  ``producers`` chain threads (:class:`CleanHandoff`, which stands in for the frame cache on
  their side). The render thread reads the frame cache; the frames it renders are written to
  the cache by the chain thread that takes them (the encoding would double the render thread's
  work: whole seed-male in flight 4.96x real time with the writes in the render thread).

numpy, OpenCV, pyarrow's Zstandard and OpenGL release the GIL, so the threads run on the cores the loop leaves
idle. Each frame is a pure function of its time, the scenario and the run seed (the image noise
is drawn from a generator seeded by the seed and the camera pose), so the frames are the same
bits whichever thread makes them; only the order of the work changes.
"""

from __future__ import annotations

import collections
import copy
import logging
import os
import threading
import time

import numpy as np

from oins.errors import OinsError
from oins.render.cache import CacheStats, FrameCache

log = logging.getLogger(__name__)

#: Chain (or cached-frame) producer threads, when the machine has the cores.
CACHED_PRODUCERS = 2
#: Clean renders the render thread may hold ready for the chain threads (each about 2 MB).
HANDOFF_FRAMES = 4
_POLL_S = 0.2


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def producers_for(renderer, truth, times_s, depth: bool) -> int:
    """How many producer threads to read the frames of ``times_s`` with: :data:`CACHED_PRODUCERS`
    (at most the cores), or 1 on one core or for a handful of frames."""
    n = min(CACHED_PRODUCERS, _cores())
    return 1 if n <= 1 or len(times_s) < 2 * n else n


class CleanHandoff(FrameCache):
    """Clean renders handed from the render thread to the chain threads, in memory: a
    :class:`~oins.render.cache.FrameCache` to the chain threads' renderers, whose ``get`` waits
    until the render thread has ``put`` the frame of that key (a frame is taken once).

    ``put`` waits while ``capacity`` frames are held; ``fail(exc)`` makes every waiting and later
    ``get`` raise ``exc``; ``close()`` releases every waiter (``put`` returns False, ``get`` raises).
    A frame put with ``store=(rgb, depth or None)`` is written to ``disk`` (the run's frame cache)
    by the thread that takes it, so the encoding leaves the render thread (one
    write at a time: the cache's counts are plain integers).
    """

    def __init__(self, capacity: int = HANDOFF_FRAMES, root="(frames in memory)", disk: FrameCache | None = None):
        self.root = root  # no folder of its own
        self.stats = CacheStats()
        self._disk = disk
        self._write_lock = threading.Lock()
        self._capacity = max(1, int(capacity))
        self._frames: dict[str, collections.deque] = {}
        self._held = 0
        self._cv = threading.Condition()
        self._error: BaseException | None = None
        self._closed = False

    def put(self, key: str, rgb: np.ndarray, depth_m: np.ndarray | None, store=None) -> bool:
        with self._cv:
            while self._held >= self._capacity and not self._closed:
                self._cv.wait(_POLL_S)
            if self._closed:
                return False
            self._frames.setdefault(key, collections.deque()).append((rgb, depth_m, store))
            self._held += 1
            self._cv.notify_all()
            return True

    def get(self, key: str, shape: tuple[int, int], depth: bool):
        with self._cv:
            while key not in self._frames:
                if self._error is not None:
                    raise self._error
                if self._closed:
                    raise OinsError("frame hand-off closed before the frame was rendered")
                self._cv.wait(_POLL_S)
            waiting = self._frames[key]
            rgb, dep, store = waiting.popleft()
            if not waiting:
                del self._frames[key]
            self._held -= 1
            self.stats.hits += 1
            self._cv.notify_all()
        if store is not None and self._disk is not None:
            with self._write_lock:
                self._disk.put(key, *store)
        return rgb, (dep if depth else None)

    def fail(self, exc: BaseException) -> None:
        with self._cv:
            self._error = exc
            self._cv.notify_all()

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._frames.clear()
            self._cv.notify_all()


class _WritesDeferred(FrameCache):
    """The run's frame cache as the render thread sees it: reads go to it, a write is only
    noted (:meth:`take`), for :class:`CleanHandoff` to make in the thread that takes the frame."""

    def __init__(self, disk: FrameCache):  # no folder of its own: ``disk``'s
        self.root, self.stats, self._disk = disk.root, disk.stats, disk
        self._noted: dict[str, tuple] = {}

    def get(self, key: str, shape: tuple[int, int], depth: bool):
        return self._disk.get(key, shape, depth)

    def put(self, key: str, rgb: np.ndarray, depth_m: np.ndarray | None) -> None:
        self._noted[key] = (rgb, depth_m)

    def take(self, key: str):
        """The ``(rgb, depth or None)`` to write for ``key``, or None (the frame came from the cache)."""
        return self._noted.pop(key, None)


class _RenderAhead:
    """The render thread: the clean renders of ``times_s`` of ``truth``, in time order, through
    the run's frame cache, put into ``handoff`` under their frame-cache keys. :attr:`busy_s`: its
    time spent rendering (or reading the cache), without its waits on a full hand-off."""

    def __init__(self, renderer, truth, times_s, need_depth: bool, handoff: CleanHandoff):
        self.busy_s = 0.0
        self._handoff = handoff
        self._thread = threading.Thread(target=self._work, args=(renderer, truth, list(times_s), need_depth),
                                        name="oins-render-clean", daemon=True)
        self._thread.start()

    def _work(self, base, truth, times, need_depth: bool) -> None:
        from oins.render.pose import camera_pose

        own = None
        try:
            own = base.clone()  # its own GL context, made in this thread
            deferred = None
            if own.frame_cache is not None:
                own.frame_cache = deferred = _WritesDeferred(own.frame_cache)
            for t in times:
                t0 = time.perf_counter()
                # the pose and key of ScenarioRenderer.render_time, so the chain side finds the frame
                pos, C_ec = camera_pose(truth, float(t), own.camera)
                pos, C_ec = np.asarray(pos, np.float64).copy(), np.asarray(C_ec, np.float64).copy()
                key = own.frame_key(pos, C_ec, float(t))
                rgb, dep = own.render_clean(pos, C_ec, depth=need_depth, t_s=float(t))
                self.busy_s += time.perf_counter() - t0
                store = deferred.take(key) if deferred is not None else None
                if not self._handoff.put(key, rgb, dep, store=store):
                    return
        except BaseException as exc:  # raised again by the chain threads' get, then by the loop
            self._handoff.fail(exc)
        finally:
            if own is not None:
                own.tiles.close()

    def join(self) -> None:
        self._thread.join()


class FrameSource:
    """The frames of ``times_s`` (M,) s of ``truth``, read ahead (see the module docstring):
    ``producers`` threads (None: :func:`producers_for`) apply the air and sensor chain, frame
    ``k`` by producer ``k mod producers``; with ``split`` (None: when ``producers`` > 1 and the
    frame cache lacks a frame) a render thread makes the clean renders for them.

    ``get(t_s)`` returns the :class:`~oins.render.renderer.Frame` of ``t_s``, one of
    ``times_s``, asked for in time order; ``close()`` stops the threads (always call it).
    :attr:`waited_s`: the consumer's time spent waiting in ``get``, :attr:`delivered` frames,
    :attr:`render_busy_s`: the render thread's time rendering (0 without one).
    """

    def __init__(self, renderer, truth, times_s, depth: bool = False, producers: int | None = None,
                 split: bool | None = None):
        from oins.render.prefetch import FramePrefetcher

        times = np.asarray(times_s, float)
        n = producers_for(renderer, truth, times, depth) if producers is None else max(1, int(producers))
        if split is None:
            split = n > 1 and bool(renderer.uncached_times(truth, times, depth=depth))
        self.producers = n
        self._index = {float(t): k % n for k, t in enumerate(times.tolist())}
        self._sources = []
        self._handoff = self._render = None
        try:
            base = renderer
            if split:
                # the depth render_clean is asked for inside ScenarioRenderer.render
                need_depth = depth or (renderer.effects and renderer._post and renderer._post_needs_depth)
                self._handoff = CleanHandoff(disk=renderer.frame_cache)
                self._render = _RenderAhead(renderer, truth, times, need_depth, self._handoff)
                base = copy.copy(renderer)  # clones of it read the clean renders from the hand-off
                base.frame_cache, base.cache_only = self._handoff, False
            for k in range(n):
                self._sources.append(FramePrefetcher(base, truth, times[k::n], depth=depth))
        except BaseException:
            self.close()
            raise
        if split:
            log.info("frames rendered by one thread, finished by %d threads (%d frames)", n, len(times))
        elif n > 1:
            log.info("frames read ahead by %d producer threads (%d frames)", n, len(times))

    def get(self, t_s: float):
        """The frame of time ``t_s`` (s), one of ``times_s``."""
        k = self._index.get(float(t_s))
        return self._sources[0 if k is None else k].get(t_s)

    @property
    def waited_s(self) -> float:
        return sum(s.waited_s for s in self._sources)

    @property
    def delivered(self) -> int:
        return sum(s.delivered for s in self._sources)

    @property
    def render_busy_s(self) -> float:
        return 0.0 if self._render is None else self._render.busy_s

    def close(self) -> None:
        if self._handoff is not None:
            self._handoff.close()  # releases the threads waiting on it
        for s in self._sources:
            s.close()
        if self._render is not None:
            self._render.join()


__all__ = ["CACHED_PRODUCERS", "CleanHandoff", "FrameSource", "producers_for"]
