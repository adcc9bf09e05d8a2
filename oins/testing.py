"""Test helpers for users' own CI (and ours): synthetic images, rendered segments, front-end scores.

Rendered segments::

    from oins.testing import render_segment, score_frontend
    seg = render_segment("demo", duration_s=3.0)          # frames with their ground truth
    scores = score_frontend(seg)                          # our front end
    scores = score_frontend(seg, frontend=my_frontend)    # yours: step(rgb, t_s, predict=None) -> (ids, uv)
    # in your test:  assert scores["match_precision"] >= 0.95

pytest fixtures (add ``pytest_plugins = ["oins.testing"]`` to your ``conftest.py``):

``oins_texture``
    an 800 x 600 procedural grey texture (session scope);
``oins_demo_segment``
    3 s of the built-in ``demo`` scenario rendered at 2 Hz (session scope).

Synthetic helpers: :func:`make_texture`, :func:`warp_homography`, :func:`apply_homography`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import cv2
import numpy as np

try:
    import pytest
except ImportError:  # pragma: no cover - the helpers work without pytest, only the fixtures need it
    pytest = None


def make_texture(rng: np.random.Generator, shape_hw=(600, 800)) -> np.ndarray:
    """Multi-octave value noise plus sharp-edged patches (fields, roads): (H, W) uint8."""
    h, w = shape_hw
    img = np.zeros((h, w), np.float32)
    for octave, amp in ((8, 1.0), (24, 0.6), (64, 0.4), (160, 0.25)):
        small = rng.random((max(2, h * octave // 800), max(2, w * octave // 800))).astype(np.float32)
        img += amp * cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    n_poly = max(1, int(250 * h * w / (600 * 800)))
    for _ in range(n_poly):  # polygons with hard edges make corners
        c = rng.uniform([0, 0], [w, h])
        pts = (c + rng.normal(0, 12, (4, 2))).astype(np.int32)
        cv2.fillConvexPoly(img, pts, float(rng.uniform(0.0, 2.5)))
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    img -= img.min()
    img *= 255.0 / max(float(img.max()), 1e-12)
    return img.astype(np.uint8)


def warp_homography(image: np.ndarray, H: np.ndarray, size_wh) -> np.ndarray:
    """Warp ``image`` by the homography ``H`` (source px -> destination px), bicubic, reflected border."""
    return cv2.warpPerspective(image, np.asarray(H, float), tuple(size_wh), flags=cv2.INTER_CUBIC,
                               borderMode=cv2.BORDER_REFLECT)


def apply_homography(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Map pixels (N, 2) through the homography ``H`` (3, 3): (N, 2)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    q = np.column_stack([uv, np.ones(len(uv))]) @ np.asarray(H, float).T
    return q[:, :2] / q[:, 2:]


# -- rendered segments -------------------------------------------------------------------------


@dataclass
class Segment:
    """A rendered stretch of a scenario with its ground truth.

    Attributes
    ----------
    scenario : the Scenario; truth : its Trajectory (this stretch)
    frames : list of :class:`oins.render.renderer.Frame` (rgb, depth_m, pose, t_s)
    camera : the PinholeCamera; caster : :class:`oins.vision.frontend.TruthCaster` (ray-cast truth)
    """

    scenario: Any
    truth: Any
    frames: list
    camera: Any
    caster: Any


_SEGMENTS: dict = {}
_SEGMENT_CACHE_SIZE = 2


def render_segment(scenario, duration_s: float = 3.0, seed: int | None = None,
                   frame_rate_hz: float | None = None, cache: bool = True) -> Segment:
    """Render ``duration_s`` of a scenario (name, path or Scenario) from its start.

    Frames at ``frame_rate_hz`` (default the ``[camera]`` rate, 2 Hz if there is no
    ``[camera]`` section: camera and terrain take their defaults when absent). With
    ``cache``, the last two segments rendered in this process are reused (rendering is
    deterministic, so a rerun would give the same frames); treat them as read-only.
    """
    from oins.scenarios.schema import load_scenario

    sc = scenario if hasattr(scenario, "route") else load_scenario(scenario)
    key = (sc.model_dump_json(), float(duration_s), seed, frame_rate_hz)
    if cache and key in _SEGMENTS:
        return _SEGMENTS[key]
    seg = _render_segment(sc, duration_s, seed, frame_rate_hz)
    if cache:
        while len(_SEGMENTS) >= _SEGMENT_CACHE_SIZE:
            del _SEGMENTS[next(iter(_SEGMENTS))]
        _SEGMENTS[key] = seg
    return seg


def _render_segment(sc, duration_s, seed, frame_rate_hz) -> Segment:
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.trajectory import generate
    from oins.vision.frontend import TruthCaster, frame_times

    truth = generate(sc.route.spec(), duration_s=duration_s)
    r = ScenarioRenderer(sc, seed=seed)
    try:
        rate = frame_rate_hz or r.camera_config.frame_rate_hz
        frames = [r.render_time(truth, float(t)) for t in frame_times(truth, rate)]
        caster = TruthCaster(r, r.camera)
    finally:
        r.close()
    return Segment(sc, truth, frames, r.camera, caster)


class _CallableFrontEnd:
    def __init__(self, fn: Callable):
        self.fn = fn

    def step(self, image, t_s, predict=None):
        return self.fn(image, t_s)


def score_frontend(segment: Segment, frontend=None, config=None) -> dict:
    """Scores of a front end on a rendered segment (``frames``, ``mean_tracks``, ``match_precision``,
    ``median_track_err_px``, ...; see :func:`oins.vision.frontend.run_frontend`).

    ``frontend``: None = ours (from ``config``, a :class:`oins.vision.config.VisionConfig`, or the
    scenario's ``[vision]``); an object with ``step(rgb, t_s, predict=None) -> (ids, uv)``; or a
    callable ``f(rgb, t_s) -> (ids (N,), uv (N, 2))`` keeping its own state.
    """
    from oins.vision.config import VisionConfig
    from oins.vision.frontend import TrackerFrontEnd, run_frontend

    cfg = config or getattr(segment.scenario, "vision", None) or VisionConfig()
    if frontend is None:
        fe = TrackerFrontEnd(cfg.tracker())
    elif hasattr(frontend, "step"):
        fe = frontend
    elif callable(frontend):
        fe = _CallableFrontEnd(frontend)
    else:
        raise TypeError("frontend must have step(image, t_s, predict=None) or be callable(image, t_s)")
    res = run_frontend(segment.frames, fe, segment.camera, segment.caster, sigma_px=cfg.sigma_px,
                       predict=cfg.predict)
    return res.metrics


if pytest is not None:

    @pytest.fixture(scope="session")
    def oins_texture() -> np.ndarray:
        """A fixed 800 x 600 procedural texture (seed 42)."""
        return make_texture(np.random.default_rng(42))

    @pytest.fixture(scope="session")
    def oins_demo_segment() -> Segment:
        """3 s of the built-in ``demo`` scenario, rendered at 2 Hz with ground truth."""
        return render_segment("demo", duration_s=3.0)
