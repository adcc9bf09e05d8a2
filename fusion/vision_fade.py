"""Fading vision: the camera sees too little texture (water, forest, cloud) to keep its tracks.

The test uses only what the aircraft has: the number of tracks the front end reports in a
frame (points seen in at least two frames) and the camera rows the filter used. Vision has
faded when the tracks stay below ``min_tracks`` for ``frames`` frames running; it has
recovered when they stay at or above it for ``frames`` frames running (the hysteresis keeps
one bad frame from raising an event). Each decision is an :class:`IntegrityEvent`
(``vision_fade`` / ``vision_recovered``, source ``camera``, statistic = the tracks in the
deciding frame, threshold = ``min_tracks``, action ``report``): the filter needs no other
action, since without tracks it has no camera rows and coasts on INS, GNSS and altimeters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oins.fusion.integrity_events import IntegrityLog


@dataclass
class FadeInterval:
    """One fade: ``t_start_s`` (decision), ``t_end_s`` (recovery; NaN while faded at the end),
    the fewest tracks seen and the camera rows used in between."""

    t_start_s: float
    t_end_s: float = float("nan")
    min_tracks: int = 0
    rows_used: int = 0


@dataclass
class VisionFadeDetector:
    """Hysteresis test on the tracks per frame; events go to ``integrity``.

    Parameters
    ----------
    min_tracks : vision has faded below this many tracks in a frame
    frames : consecutive frames needed to declare a fade or a recovery
    """

    min_tracks: int
    frames: int
    integrity: IntegrityLog = field(default_factory=IntegrityLog)
    faded: bool = False
    run: int = 0  #: consecutive frames on the other side of the threshold
    intervals: list = field(default_factory=list)

    def step(self, t_s: float, n_tracks: int, n_rows: int) -> None:
        """One frame at ``t_s`` (s) with ``n_tracks`` tracks and ``n_rows`` camera rows used."""
        low = n_tracks < self.min_tracks
        self.run = self.run + 1 if low != self.faded else 0
        if self.faded:
            iv = self.intervals[-1]
            iv.min_tracks = min(iv.min_tracks, int(n_tracks))
            iv.rows_used += int(n_rows)
        if self.run >= self.frames:
            self.faded = not self.faded
            self.run = 0
            if self.faded:
                self.integrity.add(t_s, "vision_fade", "camera", n_tracks, self.min_tracks, "report")
                self.intervals.append(FadeInterval(float(t_s), min_tracks=int(n_tracks)))
            else:
                self.integrity.add(t_s, "vision_recovered", "camera", n_tracks, self.min_tracks, "report")
                self.intervals[-1].t_end_s = float(t_s)

    def summary(self) -> dict:
        """``metrics.json`` ``filter.camera.fades``: the threshold and one entry per fade."""
        out = []
        for iv in self.intervals:
            end = None if not np.isfinite(iv.t_end_s) else iv.t_end_s
            out.append({"t_start_s": iv.t_start_s, "t_end_s": end,
                        "duration_s": None if end is None else end - iv.t_start_s,
                        "min_tracks": iv.min_tracks, "rows_used": iv.rows_used})
        return {"min_tracks": self.min_tracks, "frames": self.frames, "count": len(out), "intervals": out}


__all__ = ["VisionFadeDetector", "FadeInterval"]
