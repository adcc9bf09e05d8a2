"""Tracker: persistent IDs along a moving view, birth, death, re-identification."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from oins.errors import ValidationError
from oins.vision.tracks import Tracker, TrackerParams

STEP = np.array([2.3, 1.1])  # px per frame


def _frame(texture, k):
    """Frame k: the 320 x 240 view whose top-left corner moved by k * STEP (content moves by -k*STEP)."""
    sx, sy = 100 + k * STEP
    M = np.array([[1.0, 0, -sx], [0, 1, -sy]])
    return cv2.warpAffine(texture, M, (320, 240), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


@pytest.fixture(scope="module")
def frames(texture):
    return [_frame(texture, k) for k in range(8)]


def _run(frames, params=None, blank=()):
    tr = Tracker(params=params)
    out = []
    for k, f in enumerate(frames):
        img = np.full_like(f, 90) if k in blank else f
        out.append(tr.step(img, 0.5 * k))
    return out


def test_ids_persist_and_positions_follow_the_motion(frames):
    out = _run(frames)
    assert out[0].tracked.sum() == 0 and len(out[0].ids) > 50
    for k in range(1, len(out)):
        ft = out[k]
        t = ft.tracked
        assert t.sum() >= 0.7 * len(out[0].ids)
        moved = ft.uv[t] - ft.prev_uv[t]
        np.testing.assert_allclose(np.median(moved, axis=0), -STEP, atol=0.05)
        assert np.mean(np.linalg.norm(moved + STEP, axis=1) < 1.0) > 0.97
    # the same ID always refers to the same texture point: position + k * STEP constant
    first = {i: uv + 0 * STEP for i, uv in zip(out[0].ids, out[0].uv)}
    last = out[-1]
    common = [(first[i], uv) for i, uv in zip(last.ids, last.uv) if i in first]
    assert len(common) > 40
    a, b = map(np.array, zip(*common))
    err = np.linalg.norm(b + (len(out) - 1) * STEP - a, axis=1)
    assert np.median(err) < 0.3
    # IDs are unique within a frame
    assert all(len(np.unique(f.ids)) == len(f.ids) for f in out)


def test_reidentification_after_missed_frames(frames):
    out = _run(frames, TrackerParams(max_missed=3), blank=(3, 4))
    before = set(out[2].ids.tolist())
    assert out[3].tracked.sum() == 0 and out[4].tracked.sum() == 0
    after = out[5]
    reid = set(after.ids[after.tracked].tolist()) & before
    assert len(reid) > 0.6 * len(before)
    assert after.n_reid == len(reid)


def test_tracks_die_after_max_missed(frames):
    out = _run(frames, TrackerParams(max_missed=1), blank=(3, 4))
    before = set(out[2].ids.tolist())
    assert not (set(out[5].ids.tolist()) & before)
    assert out[4].n_died >= len(before) * 0.9
    assert out[5].n_reid == 0


def test_deterministic(frames):
    a = _run(frames[:4])
    b = _run(frames[:4])
    for x, y in zip(a, b):
        assert np.array_equal(x.ids, y.ids) and np.array_equal(x.uv, y.uv)


def test_predictor_is_used(frames):
    # A wrong prediction (20 px off) with a 10 px window finds nothing; the right one finds the tracks.
    tr = Tracker(params=TrackerParams(window_px=10.0))
    tr.step(frames[0], 0.0)
    wrong = tr.step(frames[1], 0.5, predict=lambda uv, t: uv + 20.0)
    assert wrong.tracked.sum() == 0
    tr = Tracker(params=TrackerParams(window_px=10.0))
    tr.step(frames[0], 0.0)
    right = tr.step(frames[1], 0.5, predict=lambda uv, t: uv - STEP)
    assert right.tracked.sum() > 50


def test_bad_params():
    with pytest.raises(ValidationError, match="max_missed"):
        TrackerParams(max_missed=-1)
    with pytest.raises(ValidationError, match="model"):
        TrackerParams(model="affine")
