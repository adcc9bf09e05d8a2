"""The run's camera frames, read ahead by one or more producer threads.

:class:`oins.render.prefetch.FramePrefetcher` renders (or reads from the frame cache) the
frames of the run ahead of the loop in a thread of its own. When every frame is already in
the frame cache, that thread only decodes the cached render and applies the air and sensor
chain (haze, exposure, noise), about 60 ms of CPU a 640 x 480 frame on the 2-core test
machine; the loop needs less per frame, so with one producer the loop waits on it. That work
is numpy, OpenCV and zlib, which release the GIL (the producer holds it about 13 % of its
time), so :class:`FrameSource` then splits the frames between ``producers`` prefetchers (frame
``k`` to producer ``k mod producers``), which run on the cores the loop leaves idle.

Each frame is a pure function of its time, the scenario and the run seed (the image noise is
drawn from a generator seeded by the seed and the camera pose), so the frames are the same
bits whichever producer makes them; only the order of the work changes. With frames to render
(a cold cache) one producer is used: rendering in flight is OpenGL (llvmpipe spreads it over
the cores itself), and a second producer would hold a second set of OpenGL tiles.
"""

from __future__ import annotations

import logging
import os

import numpy as np

log = logging.getLogger(__name__)

#: Producer threads when every frame is cached (and the machine has the cores).
CACHED_PRODUCERS = 2


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def producers_for(renderer, truth, times_s, depth: bool) -> int:
    """How many producer threads to read the frames of ``times_s`` with: :data:`CACHED_PRODUCERS`
    (at most the cores) when the frame cache holds every one of them, else 1."""
    n = min(CACHED_PRODUCERS, _cores())
    if n <= 1 or renderer.frame_cache is None or len(times_s) < 2 * n:
        return 1
    return n if not renderer.uncached_times(truth, times_s, depth=depth) else 1


class FrameSource:
    """The frames of ``times_s`` (M,) s of ``truth``, read ahead by ``producers``
    :class:`~oins.render.prefetch.FramePrefetcher` threads (frame ``k`` by producer ``k mod
    producers``; None: :func:`producers_for`).

    ``get(t_s)`` returns the :class:`~oins.render.renderer.Frame` of ``t_s``, one of
    ``times_s``, asked for in time order (as the prefetcher's); ``close()`` stops the producers
    (always call it). :attr:`waited_s`: the consumer's time spent waiting in ``get``,
    :attr:`delivered` frames (the prefetchers' sums).
    """

    def __init__(self, renderer, truth, times_s, depth: bool = False, producers: int | None = None):
        from oins.render.prefetch import FramePrefetcher

        times = np.asarray(times_s, float)
        n = producers_for(renderer, truth, times, depth) if producers is None else max(1, int(producers))
        self.producers = n
        self._index = {float(t): k % n for k, t in enumerate(times.tolist())}
        self._sources = []
        try:
            for k in range(n):
                self._sources.append(FramePrefetcher(renderer, truth, times[k::n], depth=depth))
        except BaseException:
            self.close()
            raise
        if n > 1:
            log.info("frames read ahead by %d producer threads (all %d frames cached)", n, len(times))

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

    def close(self) -> None:
        for s in self._sources:
            s.close()


__all__ = ["CACHED_PRODUCERS", "FrameSource", "producers_for"]
