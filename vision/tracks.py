"""Feature tracks across frames: persistent IDs, birth, death and re-identification.

Each frame: Harris corners are detected and described; the descriptors are matched to the
pool of live tracks (mutual nearest neighbour + ratio test, optionally within a window
around the position predicted from the INS pose); matches are verified by RANSAC against
the frame each track was last seen in; matched tracks take the new position and
descriptor; unmatched corners start new tracks (birth). A track not seen for more than
``max_missed`` frames dies; one seen again within that span keeps its ID
(re-identification).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from oins.errors import ValidationError
from oins.vision import harris
from oins.vision.descriptors import DescriptorParams, Describer
from oins.vision.matching import match, verify

#: ``predict(uv_last (N, 2) px, t_last_s (N,)) -> (N, 2) px`` in the new frame.
Predictor = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TrackerParams:
    """Matching and track-management parameters.

    ``ratio``/``mutual``/``max_distance``: see :func:`oins.vision.matching.match`
    (``max_distance`` in bits for ORB, in L2 units for SIFT; None = no limit);
    ``window_px``: search radius around the predicted (or, without a predictor, the last)
    position, None = whole frame; ``model``/``ransac_px``: RANSAC verification;
    ``min_matches``: a group of fewer matches cannot be verified and is rejected;
    ``max_missed``: frames a track may go unseen and still be re-identified.
    """

    ratio: float = 0.8
    mutual: bool = True
    max_distance: float | None = 64.0
    window_px: float | None = 40.0
    model: str = "homography"
    ransac_px: float = 1.5
    min_matches: int = 8
    max_missed: int = 3

    def __post_init__(self):
        if self.max_missed < 0:
            raise ValidationError("tracker.max_missed", ">= 0", self.max_missed)
        if self.window_px is not None and not self.window_px > 0:
            raise ValidationError("tracker.window_px", "> 0 or None", self.window_px)
        if self.model not in ("homography", "fundamental"):
            raise ValidationError("tracker.model", "'homography' or 'fundamental'", self.model)


@dataclass
class FrameTracks:
    """Tracked points of one frame.

    Attributes
    ----------
    t_s : frame time, s.
    frame : frame index (0-based).
    ids : (N,) int64 track IDs.
    uv : (N, 2) px positions in this frame.
    n_obs : (N,) observations of the track so far, this one included (1 = born now).
    prev_uv : (N, 2) px position at the track's previous observation (NaN when born now).
    prev_frame : (N,) frame index of the previous observation (-1 when born now).
    n_corners : corners described in this frame.
    n_reid : tracks re-identified after at least one missed frame.
    n_died : tracks that died at this frame.
    """

    t_s: float
    frame: int
    ids: np.ndarray
    uv: np.ndarray
    n_obs: np.ndarray
    prev_uv: np.ndarray
    prev_frame: np.ndarray
    n_corners: int = 0
    n_reid: int = 0
    n_died: int = 0

    @property
    def tracked(self) -> np.ndarray:
        """(N,) bool: points continuing a track (seen before)."""
        return self.n_obs >= 2


@dataclass
class _Pool:
    ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    frame: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_obs: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    desc: np.ndarray | None = None

    def take(self, mask):
        return _Pool(self.ids[mask], self.uv[mask], self.frame[mask], self.t_s[mask], self.n_obs[mask],
                     None if self.desc is None else self.desc[mask])


class Tracker:
    """Harris + descriptor tracker. Deterministic: the same frames give the same tracks."""

    def __init__(self, detector: harris.HarrisParams | None = None,
                 descriptor: DescriptorParams | None = None, params: TrackerParams | None = None):
        self.detector = detector or harris.HarrisParams()
        self.describer = Describer(descriptor)
        self.params = params or TrackerParams()
        self._pool = _Pool()
        self._next_id = 0
        self._frame = -1

    def reset(self) -> None:
        """Forget all tracks (IDs restart at 0)."""
        self._pool = _Pool()
        self._next_id = 0
        self._frame = -1

    def describe(self, image: np.ndarray):
        """Corners and descriptors of one image: ``(uv (M, 2) px, desc (M, D))``."""
        gray = harris.to_gray(image)  # once for both
        corners = harris.detect(gray, self.detector)
        desc, keep = self.describer.compute(gray, corners.uv)
        return corners.uv[keep], desc

    def step(self, image: np.ndarray, t_s: float, predict: Predictor | None = None) -> FrameTracks:
        """Process the next frame (grey or RGB (H, W[, 3]) image at time ``t_s``)."""
        p = self.params
        self._frame += 1
        f = self._frame
        uv, desc = self.describe(image)
        pool = self._pool
        n_pool = len(pool.ids)
        det_track = np.full(len(uv), -1, np.int64)  # pool index matched to each detection
        if n_pool and len(uv):
            pred = pool.uv if predict is None else np.asarray(predict(pool.uv, pool.t_s), float)
            m = match(pool.desc, desc, ratio=p.ratio, mutual=p.mutual, max_distance=p.max_distance,
                      pred_uv1=pred, uv2=uv, window_px=p.window_px)
            ok = np.zeros(len(m), bool)
            last = pool.frame[m.i1]
            for g in np.unique(last):
                sel = np.nonzero(last == g)[0]
                if len(sel) < p.min_matches:
                    continue
                inl = verify(pool.uv[m.i1[sel]], uv[m.i2[sel]], model=p.model, threshold_px=p.ransac_px)
                ok[sel[inl]] = True
            det_track[m.i2[ok]] = m.i1[ok]
        matched = det_track >= 0
        ti = det_track[matched]
        n_reid = int(np.sum(pool.frame[ti] < f - 1)) if len(ti) else 0
        prev_uv = np.full((len(uv), 2), np.nan)
        prev_frame = np.full(len(uv), -1, np.int64)
        prev_uv[matched] = pool.uv[ti]
        prev_frame[matched] = pool.frame[ti]
        ids = np.empty(len(uv), np.int64)
        n_obs = np.ones(len(uv), np.int64)
        ids[matched] = pool.ids[ti]
        n_obs[matched] = pool.n_obs[ti] + 1
        n_new = int((~matched).sum())
        ids[~matched] = np.arange(self._next_id, self._next_id + n_new)
        self._next_id += n_new
        # update the pool: matched tracks take their new observation; births join
        if n_pool:
            pool.uv[ti] = uv[matched]
            pool.frame[ti] = f
            pool.t_s[ti] = t_s
            pool.n_obs[ti] += 1
            pool.desc[ti] = desc[matched]
        born = _Pool(ids[~matched], uv[~matched].copy(), np.full(n_new, f, np.int64), np.full(n_new, float(t_s)),
                     np.ones(n_new, np.int64), desc[~matched])
        if n_pool:
            alive = pool.frame >= f - p.max_missed
            n_died = int((~alive).sum())
            pool = pool.take(alive)
            self._pool = _Pool(np.concatenate([pool.ids, born.ids]), np.concatenate([pool.uv, born.uv]),
                               np.concatenate([pool.frame, born.frame]), np.concatenate([pool.t_s, born.t_s]),
                               np.concatenate([pool.n_obs, born.n_obs]), np.concatenate([pool.desc, born.desc]))
        else:
            n_died = 0
            self._pool = born
        order = np.argsort(ids, kind="stable")
        return FrameTracks(t_s=float(t_s), frame=f, ids=ids[order], uv=uv[order], n_obs=n_obs[order],
                           prev_uv=prev_uv[order], prev_frame=prev_frame[order], n_corners=len(uv),
                           n_reid=n_reid, n_died=n_died)
