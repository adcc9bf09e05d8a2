"""The front end on rendered frames: render, track, measure, and score against truth.

For each frame time the scenario is rendered from the true camera pose, the tracker
(:class:`oins.vision.tracks.Tracker`) runs on the grey image, and each tracked point
becomes a measurement ``(t_s, track_id, u_px, v_px, sigma_px)`` for the filter. For
evaluation only, each measured pixel is ray cast into the terrain mesh (the truth of the
measured point), and scored:

``match_precision``
    share of accepted matches (a track's observation in this frame paired with its
    previous one) whose pixel lies within 1 px of the true correspondence: the previous
    observation's ray-cast point projected into this frame;
``track error``
    distance between a track's pixel and the projection of the point it was born on
    (ray cast at its first observation), so drift along a track counts;
``mean_tracks``
    tracked points (seen at least twice) per frame, frames after the first.

Truth comes from :class:`oins.terrain.raycast.TerrainRaycaster` when it is available, else
from the rendered depth map (bilinear), which agrees with ray casting to millimetres.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Protocol

import numpy as np

from oins.render.camera import PinholeCamera, sample_bilinear
from oins.render.pose import world_to_pixel

log = logging.getLogger(__name__)

#: Columns of the ``features`` log (``features.parquet``).
FEATURE_COLUMNS = (
    "t_s", "frame", "track_id", "u_px", "v_px", "sigma_px", "n_obs",
    "true_x_e_m", "true_y_e_m", "true_z_e_m", "true_hit", "match_err_px", "track_err_px",
)

MATCH_OK_PX = 1.0


class FrontEnd(Protocol):
    """What a front end must do to be scored: ``step(image, t_s, predict=None) -> (ids (N,), uv (N, 2))``.

    ``image`` is (H, W, 3) uint8 RGB; ``predict`` (optional) maps pixels (N, 2) seen at
    times (N,) to their predicted position in this frame.
    """

    def step(self, image: np.ndarray, t_s: float, predict=None): ...


class TrackerFrontEnd:
    """Adapter of our :class:`oins.vision.tracks.Tracker` to :class:`FrontEnd`."""

    def __init__(self, tracker):
        self.tracker = tracker

    def step(self, image, t_s, predict=None):
        ft = self.tracker.step(image, t_s, predict=predict)
        return ft.ids, ft.uv


@dataclass
class FramePose:
    t_s: float
    cam_pos_e_m: np.ndarray
    C_ec: np.ndarray
    centre_range_m: float


class PlanePredictor:
    """Predicts where pixels of earlier frames appear now, from the camera poses (INS) alone.

    A pixel of frame j is intersected with the local horizontal plane through the point
    seen at the centre of frame j (at the range measured there, as a radar altimeter
    would) and projected into the current frame. Parallax of the relief is not modelled;
    at 4000 m it moves a point by a fraction of a pixel between frames.

    ``camera`` is the camera the estimator assumes (a :class:`oins.render.camera.PinholeCamera`,
    with its lens distortion).
    """

    def __init__(self, camera: PinholeCamera):
        self.camera = camera
        self.poses: dict[float, FramePose] = {}

    def add(self, pose: FramePose) -> None:
        self.poses[pose.t_s] = pose

    def forget_before(self, t_s: float) -> None:
        for t in [t for t in self.poses if t < t_s]:
            del self.poses[t]

    def __call__(self, now: FramePose) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        def predict(uv: np.ndarray, t_last: np.ndarray) -> np.ndarray:
            out = np.array(uv, float, copy=True)
            for t in np.unique(t_last):
                p = self.poses.get(float(t))
                if p is None or not np.isfinite(p.centre_range_m) or p.centre_range_m <= 0:
                    continue
                sel = t_last == t
                d = self.camera.pixel_rays(uv[sel]) @ p.C_ec.T
                centre = p.cam_pos_e_m + p.C_ec[:, 2] * p.centre_range_m
                up = centre / np.linalg.norm(centre)
                s = ((centre - p.cam_pos_e_m) @ up) / (d @ up)
                X = p.cam_pos_e_m + s[:, None] * d
                q, z = world_to_pixel(X, now.cam_pos_e_m, now.C_ec, self.camera)
                good = np.isfinite(q).all(axis=1) & (z > 0) & (s > 0)
                idx = np.nonzero(sel)[0]
                out[idx[good]] = q[good]
            return out

        return predict


class NavPoses:
    """Camera poses from a navigation solution (the INS), for predicting where tracks appear.

    ``nav`` has ``t_s``, ``lat_rad``, ``lon_rad``, ``h_m`` (K,) and ``C_nb`` (K, 3, 3), e.g.
    :class:`oins.fusion.strapdown.NavSolution`; the sample nearest in time is used.
    """

    def __init__(self, nav, camera, ellipsoid):
        self.nav = nav
        self.camera = camera
        self.ellipsoid = ellipsoid
        self._C_nb = nav.C_nb

    def __call__(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        from oins import earth

        n = self.nav
        i = int(np.clip(np.searchsorted(n.t_s, t_s), 0, len(n.t_s) - 1))
        if i > 0 and abs(n.t_s[i - 1] - t_s) < abs(n.t_s[i] - t_s):
            i -= 1
        lat, lon, h = float(n.lat_rad[i]), float(n.lon_rad[i]), float(n.h_m[i])
        C_eb = earth.C_en(lat, lon) @ self._C_nb[i]
        r = np.array(earth.geodetic_to_ecef(lat, lon, h, self.ellipsoid), float)
        return r + C_eb @ self.camera.lever_arm_b_m, C_eb @ self.camera.C_bc


class MapGroundRange:
    """Range along the optical axis to the onboard height map's level below the camera (m):
    what a navigation pose plus the aircraft's map give, for the prediction windows."""

    def __init__(self, terrain, scenario, ellipsoid):
        from oins.terrain.onboard_map import OnboardHeightMap

        self.map = OnboardHeightMap.for_terrain(terrain, getattr(scenario, "height_map", None))
        self.ellipsoid = ellipsoid

    def __call__(self, pose: "FramePose") -> float:
        from oins import earth

        lat, lon, h = earth.ecef_to_geodetic(*pose.cam_pos_e_m, self.ellipsoid)
        h_ground = float(self.map.height_m(np.array([lat]), np.array([lon]))[0])
        up = earth.C_en(lat, lon)[:, 2]
        cos_axis = -float(pose.C_ec[:, 2] @ up)
        return (h - h_ground) / cos_axis if cos_axis > 0.05 else float("nan")


def centre_range(depth_m: np.ndarray) -> float:
    """Range along the optical axis at the image centre (median of the central 5x5 depths), m."""
    h, w = depth_m.shape
    c = depth_m[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3]
    c = c[c > 0]
    return float(np.median(c)) if len(c) else float("nan")


class TruthCaster:
    """Ground-truth 3-D points of pixels: the mesh ray caster if available, else the depth map."""

    def __init__(self, renderer=None, camera=None):
        self.camera = camera
        self._rc = None
        if renderer is not None:
            try:
                from oins.terrain.raycast import TerrainRaycaster

                self._rc = TerrainRaycaster(renderer.terrain)
            except ImportError as exc:  # open3d missing: depth maps still give the truth
                log.warning("ray caster unavailable (%s); truth from depth maps", exc)
                self._rc = None

    @property
    def source(self) -> str:
        return "raycast" if self._rc is not None else "depth"

    def cast(self, frame, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ECEF points (N, 3) m and hit flags (N,) of pixels ``uv`` (N, 2) of a rendered frame."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if len(uv) == 0:
            return np.zeros((0, 3)), np.zeros(0, bool)
        if self._rc is not None:
            pts, hit = self._rc.cast(frame.cam_pos_e_m, frame.C_ec, uv, self.camera)
            return np.asarray(pts, float), np.asarray(hit, bool)
        z = sample_bilinear(frame.depth_m, uv)
        # bilinear depth across an edge with "no terrain" (0) is not a point
        h, w = frame.depth_m.shape
        ui = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
        vi = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
        hit = np.isfinite(z) & (z > 0) & (frame.depth_m[vi, ui] > 0)
        cam = self.camera if self.camera is not None else PinholeCamera(
            frame.depth_m.shape[1], frame.depth_m.shape[0], frame.K, dist_coeffs=frame.dist_coeffs)
        rays = cam.pixel_rays(uv)  # z = 1, through the lens distortion
        pts = frame.cam_pos_e_m + (rays * np.where(hit, z, np.nan)[:, None]) @ frame.C_ec.T
        return pts, hit


@dataclass
class FrontEndResult:
    """Measurements (rows of :data:`FEATURE_COLUMNS`) and scores of a front-end run."""

    table: np.ndarray | None  #: None when the rows went to a file as they came (FrontEndScorer's sink)
    metrics: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.table[:, FEATURE_COLUMNS.index(name)]


def _to_gray(rgb):
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


class FrontEndScorer:
    """Scores a front end frame by frame against the truth (evaluation only: the estimator
    never reads it) and collects the rows of :data:`FEATURE_COLUMNS`.

    ``add(frame, ids, uv, ms)`` after each frame (the rendered :class:`oins.render.renderer.Frame`
    with its TRUE pose, the front end's track ids (N,) and pixels (N, 2), its time in ms);
    ``result(**extra_metrics)`` at the end.

    ``sink``: an :class:`oins.io.TableWriter` of :data:`FEATURE_COLUMNS` that takes each
    frame's rows as they are scored (the whole seed route's rows are 0.6 GB as float64); the
    result's ``table`` is then None and the rows are in the sink's file. Without one the rows
    are kept for the result.

    ``forget_after_frames``: a track unseen for more than this many frames is forgotten (its
    points and count; the totals keep it), for a front end whose tracks die after that many
    missed frames and whose track ids are never reused (the tracker: ``max_missed + 1``); the
    whole seed route has 400,000 tracks. None keeps every track.
    """

    def __init__(self, camera, truth_caster: TruthCaster, sigma_px: float = 0.3, sink=None,
                 forget_after_frames: int | None = None):
        self.camera = camera  # the TRUE camera (with its lens distortion): scoring is truth
        self.caster = truth_caster
        self.sigma_px = float(sigma_px)
        self.births: dict[int, np.ndarray] = {}  # track id -> ECEF point at birth
        self.last_pt: dict[int, np.ndarray] = {}  # track id -> ECEF point of its latest observation
        self.count: dict[int, int] = {}  # track id -> observations so far
        self.last_frame: dict[int, int] = {}  # track id -> frame of its latest observation
        self.forget_after = None if forget_after_frames is None else int(forget_after_frames)
        self.forgotten = 0  # tracks forgotten so far
        self.forgotten_obs = 0  # and their observations
        self.rows: list[np.ndarray] = []
        self.sink = sink
        self.n_tracked: list[int] = []
        self.n_points: list[int] = []
        self.match_err: list[np.ndarray] = []
        self.track_err: list[np.ndarray] = []
        self.ms: list[float] = []

    def add(self, fr, ids, uv, ms: float = 0.0, n_obs=None) -> None:
        """Score one frame; ``n_obs`` (N,): the front end's own observation counts, recorded in
        the ``n_obs`` column instead of the scorer's count (what the filter was given)."""
        k = len(self.n_points)
        self.ms.append(float(ms))
        ids = np.asarray(ids, np.int64).reshape(-1)
        uv = np.asarray(uv, float).reshape(-1, 2)
        pts, hit = self.caster.cast(fr, uv)
        seen = np.array([i in self.births for i in ids.tolist()], bool)
        match_err = np.full(len(ids), np.nan)
        track_err = np.full(len(ids), np.nan)
        n_obs_in, n_obs = n_obs, np.ones(len(ids))
        if seen.any():
            prev = np.stack([self.last_pt[i] for i in ids[seen].tolist()])
            born = np.stack([self.births[i] for i in ids[seen].tolist()])
            # scored against the TRUE camera pose (the navigation pose only steers the prediction)
            q_prev, _ = world_to_pixel(prev, fr.cam_pos_e_m, fr.C_ec, self.camera)
            q_born, _ = world_to_pixel(born, fr.cam_pos_e_m, fr.C_ec, self.camera)
            match_err[seen] = np.linalg.norm(uv[seen] - q_prev, axis=1)
            track_err[seen] = np.linalg.norm(uv[seen] - q_born, axis=1)
        for j, (i, p, h) in enumerate(zip(ids.tolist(), pts, hit)):
            self.count[i] = self.count.get(i, 0) + 1
            n_obs[j] = self.count[i]
            if i not in self.births:
                self.births[i] = p if h else np.full(3, np.nan)
            self.last_pt[i] = p if h else np.full(3, np.nan)
            self.last_frame[i] = k
        self.n_tracked.append(int(seen.sum()))
        self.n_points.append(len(ids))
        # float32: the whole seed route has 5.6 million matches (medians and shares need no more)
        self.match_err.append(match_err[seen].astype(np.float32))
        self.track_err.append(track_err[seen].astype(np.float32))
        if self.forget_after is not None:
            self._forget(k - self.forget_after)
        if n_obs_in is not None:
            n_obs = np.asarray(n_obs_in, float).reshape(-1)
        rows = np.column_stack([
            np.full(len(ids), float(fr.t_s)), np.full(len(ids), k), ids, uv, np.full(len(ids), self.sigma_px), n_obs,
            pts, hit.astype(float), match_err, track_err])
        if self.sink is not None:
            self.sink.append(rows)
        else:
            self.rows.append(rows)

    def _forget(self, before_frame: int) -> None:
        """Forget the tracks last seen before ``before_frame`` (they are dead)."""
        dead = [i for i, f in self.last_frame.items() if f < before_frame]
        for i in dead:
            self.forgotten_obs += self.count.pop(i)
            del self.births[i], self.last_pt[i], self.last_frame[i]
        self.forgotten += len(dead)

    def result(self, **extra) -> FrontEndResult:
        """The scores and the feature table; the per-frame rows are handed over to the table
        (:attr:`rows` is emptied: on the whole seed route they are half a gigabyte); with a
        ``sink``, the table is None (the rows are in the sink, which the caller closes)."""
        table = None if self.sink is not None else \
            np.concatenate(self.rows) if self.rows else np.zeros((0, len(FEATURE_COLUMNS)))
        self.rows = []
        me = np.concatenate(self.match_err) if self.match_err else np.zeros(0)
        te = np.concatenate(self.track_err) if self.track_err else np.zeros(0)
        n_matches = len(me)
        me_f = me[np.isfinite(me)]
        te_f = te[np.isfinite(te)]
        del me, te  # the whole seed route's are 6 million each: hold one copy at a time
        nt = self.n_tracked
        metrics = {
            "frames": len(self.n_points),
            "mean_tracks": float(np.mean(nt[1:])) if len(nt) > 1 else 0.0,
            "min_tracks": int(np.min(nt[1:])) if len(nt) > 1 else 0,
            "mean_points": float(np.mean(self.n_points)) if self.n_points else 0.0,
            "matches": int(n_matches),
            "match_precision": float(np.mean(me_f <= MATCH_OK_PX)) if len(me_f) else float("nan"),
            "wrong_matches": int(np.sum(me_f > MATCH_OK_PX)),
            "median_match_err_px": float(np.median(me_f)) if len(me_f) else float("nan"),
            "median_track_err_px": float(np.median(te_f)) if len(te_f) else float("nan"),
            "p95_track_err_px": float(np.percentile(te_f, 95)) if len(te_f) else float("nan"),
            "tracks": int(len(self.births) + self.forgotten),
            "mean_track_length": (float((sum(self.count.values()) + self.forgotten_obs) / (len(self.count) + self.forgotten))
                                  if self.count or self.forgotten else 0.0),
            "ms_per_frame": float(np.mean(self.ms)) if self.ms else 0.0,
            "truth": self.caster.source,
        }
        metrics.update(extra)
        metrics = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in metrics.items()}
        return FrontEndResult(table=table, metrics=metrics)


def run_frontend(frames: Iterable, frontend, camera, truth_caster: TruthCaster, sigma_px: float = 0.3,
                 predict: bool = True, progress: Callable[[float], None] | None = None,
                 n_frames: int | None = None, nav_pose: Callable[[float], tuple] | None = None,
                 ground_range: Callable[[FramePose], float] | None = None,
                 nominal_camera=None) -> FrontEndResult:
    """Run ``frontend`` over rendered frames and score it against the truth (open loop).

    Parameters
    ----------
    frames : iterable of :class:`oins.render.renderer.Frame` (with ``t_s`` set)
    frontend : a :class:`FrontEnd` (e.g. :class:`TrackerFrontEnd`)
    camera : the :class:`oins.render.camera.PinholeCamera` that rendered them
    truth_caster : :class:`TruthCaster`
    sigma_px : pixel noise reported with every measurement
    predict : give the front end the pose-based :class:`PlanePredictor`
    nav_pose : ``t_s -> (cam_pos_e_m, C_ec)`` from the navigation solution (e.g. :class:`NavPoses`)
        for the prediction; None = the frames' true poses (an evaluation of the matcher alone)
    ground_range : ``FramePose -> range along the optical axis`` (m) for the prediction, from a
        sensor or a map; None = the rendered depth at the centre (evaluation only: with a
        ``nav_pose`` give a sensor-based range). The closed navigation loop does not use this
        function (see :mod:`oins.scenarios.navigation`).
    nominal_camera : the camera the estimator assumes, for the prediction (default ``camera``);
        scoring always uses ``camera``.
    """
    predictor = PlanePredictor(nominal_camera if nominal_camera is not None else camera)
    scorer = FrontEndScorer(camera, truth_caster, sigma_px)
    for k, fr in enumerate(frames):
        if nav_pose is None:
            p_nav, C_nav = fr.cam_pos_e_m, fr.C_ec
        else:
            p_nav, C_nav = nav_pose(float(fr.t_s))
        pose = FramePose(float(fr.t_s), np.asarray(p_nav, float), np.asarray(C_nav, float), float("nan"))
        pose.centre_range_m = centre_range(fr.depth_m) if ground_range is None else float(ground_range(pose))
        t0 = time.perf_counter()
        pred = predictor(pose) if (predict and predictor.poses) else None
        ids, uv = frontend.step(fr.rgb, pose.t_s, predict=pred)
        ms = 1e3 * (time.perf_counter() - t0)
        predictor.add(pose)
        predictor.forget_before(pose.t_s - 60.0)
        scorer.add(fr, ids, uv, ms)
        if progress is not None and n_frames:
            progress((k + 1) / n_frames)
    if progress is not None:
        progress(1.0)
    return scorer.result(prediction=("off" if not predict else "truth pose" if nav_pose is None
                                     else "navigation solution"))


def frame_times(truth, rate_hz: float, max_frames: int = 0) -> np.ndarray:
    """Frame times (s) at ``rate_hz`` over the trajectory, at most ``max_frames`` (0 = all)."""
    dt = 1.0 / rate_hz
    n = int(np.floor((truth.t_s[-1] - truth.t_s[0]) / dt + 1e-9)) + 1
    if max_frames:
        n = min(n, max_frames)
    return truth.t_s[0] + dt * np.arange(n)


def run_scenario_frontend(scenario, truth, config=None, renderer=None, frontend=None, seed: int | None = None,
                          progress: Callable[[float], None] | None = None, nav=None) -> FrontEndResult:
    """Render ``scenario`` along ``truth`` and run (and score) a front end on it.

    ``config`` is the ``[vision]`` section (default: the scenario's, else defaults);
    ``frontend`` defaults to our tracker built from it; ``nav`` (a navigation solution,
    see :class:`NavPoses`) gives the poses for the prediction windows (default: truth).
    """
    from oins.vision.config import VisionConfig

    cfg = config or getattr(scenario, "vision", None) or VisionConfig()
    own = renderer is None
    if own:
        from oins.render.renderer import ScenarioRenderer

        renderer = ScenarioRenderer(scenario, seed=seed)
    try:
        rate = cfg.frame_rate_hz or renderer.camera_config.frame_rate_hz
        times = frame_times(truth, rate, cfg.max_frames)
        fe = frontend or TrackerFrontEnd(cfg.tracker())
        caster = TruthCaster(renderer, renderer.camera)
        frames = (renderer.render_time(truth, float(t)) for t in times)
        nav_pose = None if nav is None else NavPoses(nav, renderer.camera, truth.ellipsoid)
        ground = None if nav is None else MapGroundRange(renderer.terrain, scenario, truth.ellipsoid)
        res = run_frontend(frames, fe, renderer.camera, caster, sigma_px=cfg.sigma_px, predict=cfg.predict,
                           progress=progress, n_frames=len(times), nav_pose=nav_pose, ground_range=ground,
                           nominal_camera=getattr(renderer, "nominal_camera", None))
        res.metrics["frame_rate_hz"] = float(rate)
        return res
    finally:
        if own:
            renderer.close()
