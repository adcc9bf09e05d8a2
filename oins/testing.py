"""Test helpers for users' own CI (and ours): synthetic images, rendered segments, front-end scores,
the filter's figures over a GNSS outage.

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
Filter runs: :func:`outage_figures` (error, covariance and free-inertial drift over a total
GNSS outage, for statistics over seeds).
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


def small_demo_toml(path, width_px: int = 320, height_px: int = 240, sensor: str | None = None):
    """Write a scenario file with the built-in ``demo`` route and seed and a small ``[camera]``
    (``width_px`` x ``height_px`` at 2 Hz, no previews, ``sensor`` if given, e.g. ``"off"``; the
    other sections at their defaults): a quick scenario for dataset tests. Returns ``path``
    (a :class:`pathlib.Path`)."""
    import json
    import tomllib
    from importlib import resources
    from pathlib import Path

    path = Path(path)
    data = tomllib.loads(resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text())
    lines = ['name = "dataset-test"', f"seed = {data['seed']}", "", "[route]"]
    r = data["route"]
    for k in ("ellipsoid", "ground_speed_kmh", "max_bank_deg", "time_step_s"):
        lines.append(f"{k} = {json.dumps(r[k])}")
    lines.append("waypoints = [" + ", ".join(
        "{ lat_deg = %r, lon_deg = %r, h_m = %r }" % (w["lat_deg"], w["lon_deg"], w["h_m"]) for w in r["waypoints"])
        + "]")
    lines += ["", "[camera]", f"width_px = {int(width_px)}", f"height_px = {int(height_px)}", "frame_rate_hz = 2.0",
              "preview_frames = 0"] + ([f"sensor = {json.dumps(sensor)}"] if sensor is not None else [])
    path.write_text("\n".join(lines) + "\n")
    return path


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
                   frame_rate_hz: float | None = None, cache: bool = True,
                   progress: Callable[[float], None] | None = None) -> Segment:
    """Render ``duration_s`` of a scenario (name, path or Scenario) from its start.

    Frames at ``frame_rate_hz`` (default the ``[camera]`` rate, 2 Hz if there is no
    ``[camera]`` section: camera and terrain take their defaults when absent). With
    ``cache``, the last two segments rendered in this process are reused (rendering is
    deterministic, so a rerun would give the same frames); treat them as read-only.
    ``progress``: called with the fraction of frames rendered (0..1).
    """
    from oins.scenarios.schema import load_scenario

    sc = scenario if hasattr(scenario, "route") else load_scenario(scenario)
    key = (sc.model_dump_json(), float(duration_s), seed, frame_rate_hz)
    if cache and key in _SEGMENTS:
        return _SEGMENTS[key]
    seg = _render_segment(sc, duration_s, seed, frame_rate_hz, progress)
    if cache:
        while len(_SEGMENTS) >= _SEGMENT_CACHE_SIZE:
            del _SEGMENTS[next(iter(_SEGMENTS))]
        _SEGMENTS[key] = seg
    return seg


def _render_segment(sc, duration_s, seed, frame_rate_hz, progress=None) -> Segment:
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.trajectory import generate
    from oins.vision.frontend import TruthCaster, frame_times

    truth = generate(sc.route.spec(), duration_s=duration_s)
    r = ScenarioRenderer(sc, seed=seed)
    try:
        rate = frame_rate_hz or r.camera_config.frame_rate_hz
        times = frame_times(truth, rate)
        frames = []
        for i, t in enumerate(times):
            frames.append(r.render_time(truth, float(t)))
            if progress is not None:
                progress((i + 1) / len(times))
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


def outage_figures(ctx) -> dict:
    """The filter's figures over the (first to last) epochs without pseudorange rows of a run.

    ``ctx``: a :class:`oins.scenarios.runner.RunContext` after the inertial, gnss and filter
    stages. Returns ``t_start_s``, ``t_end_s`` (the last epoch before the outage and its last
    epoch), ``total`` (no pseudorange row in between), ``err_en_m`` (2,) and ``P_en_m2`` (2, 2)
    the filter's horizontal error (east, north) and its covariance at the end, ``sigma_start_m``
    and ``sigma_end_m`` its horizontal 1-sigma at both ends, ``free_drift_m`` the horizontal
    drift of the free-inertial error over the same interval.
    """
    from oins.fusion import error_model as em
    from oins.fusion.scoring import errors_against_truth

    res = ctx.products["filter"]
    out = np.flatnonzero(res.n_used[:, 0] == 0)
    a, b = out[0] - 1, out[-1]
    t = res.solution.t_s
    err = errors_against_truth(res.solution, ctx.truth, stride=int(round((t[1] - t[0]) / (ctx.truth.t_s[1] -
                                                                                           ctx.truth.t_s[0]))))
    free = ctx.products["free_inertial"]
    ferr = errors_against_truth(free, ctx.truth, stride=1)
    ia, ib = (int(np.argmin(np.abs(free.t_s - t[i]))) for i in (a, b))
    s = np.hypot(res.sigma[:, em.IE], res.sigma[:, em.IN])
    return dict(t_start_s=float(t[a]), t_end_s=float(t[b]), total=bool(np.all(res.n_used[a + 1:b + 1, 0] == 0)),
                err_en_m=np.array([err["east_m"][b], err["north_m"][b]]), P_en_m2=res.P_nees[b][:2, :2].copy(),
                sigma_start_m=float(s[a]), sigma_end_m=float(s[b]),
                free_drift_m=float(np.hypot(ferr["east_m"][ib] - ferr["east_m"][ia],
                                            ferr["north_m"][ib] - ferr["north_m"][ia])))


if pytest is not None:

    @pytest.fixture(scope="session")
    def oins_texture() -> np.ndarray:
        """A fixed 800 x 600 procedural texture (seed 42)."""
        return make_texture(np.random.default_rng(42))

    @pytest.fixture(scope="session")
    def oins_demo_segment() -> Segment:
        """3 s of the built-in ``demo`` scenario, rendered at 2 Hz with ground truth."""
        return render_segment("demo", duration_s=3.0)


#: The stages the filter needs (no camera): what :func:`fly_filter_stages` runs.
FILTER_STAGES = ("truth", "baro", "inertial", "gnss", "filter")


def fly_filter_stages(scenario, out_dir, seed=None, duration_s=None, truth_of=None):
    """Run the stages of :data:`FILTER_STAGES` into ``out_dir``; returns the run context
    (metrics and products). ``truth_of``: an earlier context of the same route and duration
    whose truth is reused (the truth depends on neither the seed nor the sensors)."""
    from oins.scenarios.runner import STAGES, RunContext

    ctx = RunContext(scenario=scenario, seed=scenario.seed if seed is None else seed, out_dir=out_dir,
                     duration_s=duration_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    if truth_of is not None:
        ctx.truth = truth_of.truth
        ctx.products["truth_fine"] = truth_of.products["truth_fine"]
    for name, stage in STAGES:
        if name in FILTER_STAGES and not (name == "truth" and truth_of is not None):
            stage(ctx)
    return ctx
