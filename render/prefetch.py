"""Frames rendered ahead of their use, in a thread of their own.

The navigation loop consumes frames in time order, and between two frames it runs the front
end and the filter. Rendering (OSMesa/llvmpipe) spends its time in OpenGL calls, which
release the GIL, so a producer thread that renders the next frames while the loop works on
the current one uses the second core. The producer owns its own OpenGL context (a context is
bound to the thread that made it) and shares the terrain (its tile cache is thread-safe), the
cameras and the frame cache with the run's :class:`~oins.render.renderer.ScenarioRenderer`.
The frames are the same bits as those rendered in the loop itself: only the order of the work
changes, not its inputs.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np

from oins.errors import OinsError

_POLL_S = 0.2


class FramePrefetcher:
    """Renders the frames of ``times_s`` (M,) s of ``truth`` ahead, at most ``ahead`` at a time.

    ``get(t_s)`` returns the :class:`~oins.render.renderer.Frame` of ``t_s`` (frames of earlier
    times not asked for are skipped); ``close()`` stops the producer (always call it, e.g. in a
    ``finally``). An exception in the producer is raised again by ``get``. :attr:`waited_s`:
    the consumer's time spent waiting in ``get`` (the loop waits on the renderer when it is
    large), :attr:`delivered` frames.
    """

    def __init__(self, renderer, truth, times_s, depth: bool = False, ahead: int = 3):
        self.waited_s = 0.0
        self.delivered = 0
        self._times = np.asarray(times_s, float)
        self._q: queue.Queue = queue.Queue(maxsize=max(1, int(ahead)))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, args=(renderer, truth, bool(depth)),
                                        name="oins-render-ahead", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _work(self, base, truth, depth: bool) -> None:
        own = None
        try:
            own = base.clone()  # its own GL context, made in this thread
            for t in self._times.tolist():
                if self._stop.is_set() or not self._put((t, own.render_time(truth, t, depth=depth), None)):
                    return
            self._put((float("inf"), None, None))
        except BaseException as exc:  # handed to the consumer, which raises it
            self._put((float("nan"), None, exc))
        finally:
            if own is not None:
                own.tiles.close()

    def get(self, t_s: float):
        """The frame of time ``t_s`` (s), one of ``times_s``."""
        t0 = time.perf_counter()
        try:
            return self._get(t_s)
        finally:
            self.waited_s += time.perf_counter() - t0
            self.delivered += 1

    def _get(self, t_s: float):
        while True:
            if not self._thread.is_alive() and self._q.empty():
                raise OinsError(f"frame renderer stopped before t = {t_s:.3f} s")
            try:
                t, frame, exc = self._q.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if exc is not None:
                raise exc
            if abs(t - t_s) <= 1e-9:
                return frame
            if t > t_s:
                raise OinsError(f"no frame rendered for t = {t_s:.3f} s (next one at {t:.3f} s)")

    def close(self) -> None:
        self._stop.set()
        while True:
            try:
                self._q.get_nowait()
            except queue.Empty:
                break
        self._thread.join()


__all__ = ["FramePrefetcher"]
