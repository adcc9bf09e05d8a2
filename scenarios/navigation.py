"""The navigation half of a run in one time-ordered loop: INS, GNSS, altimeters, camera.

Stage ``filter`` of ``oins fly``. The filter (:func:`oins.fusion.filter.run_filter`) drives
the clock; at each camera frame time it hands its current state to :class:`CameraAiding`,
which

1. asks the simulator for the frame (the renderer, from the TRUE pose: the image is the
   camera's output; its depth buffer and pose are never read by the estimator),
2. predicts where the live tracks appear from the filter's own camera poses and the
   onboard height map (:class:`MapPredictor`), and runs the front end with those windows,
3. forms the pixel rows of the tracked landmarks and updates the filter at the frame time
   (:mod:`oins.fusion.camera_model`),
4. drops landmarks whose tracks died or were rejected twice, and starts new ones from the
   longest-lived tracks in the emptiest parts of the image (a bounded, well-spread set),
   each initialized from the filter's pose, its pixel and the map, with its cross-covariance;
5. records every landmark it used with the filter's estimate and covariance when it is
   dropped (and at the end for those still in use: :meth:`CameraAiding.finish`) in a
   :class:`oins.fusion.landmark_map.LandmarkMap` (``landmarks.csv``, ``landmarks.geojson``),
6. watches for fading vision (too few tracks: water, forest, cloud) with
   :class:`oins.fusion.vision_fade.VisionFadeDetector`, whose ``vision_fade`` /
   ``vision_recovered`` events are in :attr:`CameraAiding.integrity`.

The front end is scored against the truth by :class:`oins.vision.frontend.FrontEndScorer`
(evaluation only). Radar-altimeter rows come from :class:`oins.fusion.radalt_model.RadarAltimeterAiding`.
``[filter] camera_measurements = "exact"`` replaces rendering and tracking by exact
projections of map points from the true pose (a test mode: with ideal sensors the filter
must then keep every error below 1 cm).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time

import numpy as np

from oins import earth, heap
from oins.errors import InputError
from oins.fusion.camera_model import CameraRows, NominalCamera, initialize_landmark, intersect_map
from oins.fusion.map_field import FREE, CorrectedMap, MapErrorGrid, ensure_nodes
from oins.fusion.landmark_map import END_ACTIVE, END_LOST, END_REJECTED, CalibrationLink, LandmarkMap
from oins.fusion.vision_fade import VisionFadeDetector

log = logging.getLogger(__name__)

#: Flight time between two :func:`oins.heap.release` calls of the navigation loop, s.
HEAP_RELEASE_S = 60.0


class MapPredictor:
    """Predicted pixels of earlier observations, from the filter's poses and the onboard map.

    For each past frame the filter's estimated camera pose and the map height below its
    optical axis are kept; a pixel seen then is intersected with the horizontal plane at
    that height and projected with the current estimated pose. Relief parallax is not
    modelled (a fraction of a pixel between frames at 4000 m).
    """

    def __init__(self, camera: NominalCamera, height_map, keep_s: float = 60.0):
        self.camera = camera
        self.height_map = height_map
        self.keep_s = keep_s
        self.frames: dict[float, tuple] = {}

    def add(self, t_s: float, nom) -> None:
        h = float(self.height_map.height_m(np.array([nom.nav.lat_rad]), np.array([nom.nav.lon_rad]))[0])
        if np.isfinite(h):
            self.frames[t_s] = (nom, h)
        for t in [t for t in self.frames if t < t_s - self.keep_s]:
            del self.frames[t]

    def predictor(self, nom_now):
        cam = self.camera

        def predict(uv: np.ndarray, t_last: np.ndarray) -> np.ndarray:
            out = np.array(uv, float, copy=True)
            X = np.full((len(out), 3), np.nan)  # the points on the ground, ECEF m
            for t in np.unique(t_last):
                entry = self.frames.get(float(t))
                if entry is None:
                    continue
                nom_then, h_ground = entry
                sel = np.flatnonzero(t_last == t)
                r_c, _ = cam.pose(nom_then)
                d = cam.pixel_rays_e(nom_then, uv[sel])
                lat, lon, h = earth.ecef_to_geodetic(*r_c, nom_then.ellipsoid)
                up = earth.C_en(lat, lon)[:, 2]
                cos_inc = -(d @ up)
                s = np.where(cos_inc > 0.05, (h - h_ground) / np.maximum(cos_inc, 0.05), np.nan)
                X[sel] = r_c + s[:, None] * d
            q, z = cam.project_points(nom_now, X)
            good = np.isfinite(q).all(axis=1) & (z > 0)
            out[good] = q[good]
            return out

        return predict


class ExactFrontEnd:
    """Test mode: exact pixels of map grid nodes seen from the TRUE pose by the TRUE camera,
    plus optional white noise of ``noise_px`` (the simulator's draw, stream ``"camera.exact"``).
    Nodes inside the forced water and forest regions (``[[terrain.cover]]``) are not seen: that
    ground has no corners (the renderer's frames there give the Harris detector next to none).

    ``observe(t_s) -> (ids (N,), uv (N, 2), n_obs (N,))``; ids are the nodes' grid indices.
    """

    def __init__(self, truth_pose, true_camera: NominalCamera, height_map, spacing_nodes: int = 3,
                 noise_px: float = 0.0, rng: np.random.Generator | None = None):
        self.truth_pose = truth_pose  # t_s -> Nominal with the true pose
        self.camera = true_camera
        self.map = height_map
        self.step = int(spacing_nodes)
        self.count: dict[int, int] = {}
        self.noise_px = float(noise_px)
        self.rng = rng

    def observe(self, t_s: float):
        nom = self.truth_pose(t_s)
        nav = nom.nav
        s = self.map.spacing_m * self.step
        x0, y0 = self.map.terrain.geodetic_to_plane(np.array([nav.lat_rad]), np.array([nav.lon_rad]))
        r = int(np.ceil(nav.h_m * 1.0 / s))
        ci, cj = int(np.floor(x0[0] / s)), int(np.floor(y0[0] / s))
        ii, jj = np.meshgrid(np.arange(ci - r, ci + r + 1), np.arange(cj - r, cj + r + 1), indexing="ij")
        ii, jj = ii.ravel() * self.step, jj.ravel() * self.step
        cover = getattr(getattr(self.map.terrain, "heightfield", None), "cover", None)
        if cover:
            x, y = ii * self.map.spacing_m, jj * self.map.spacing_m
            seen = (cover.cover_m(x, y, "water") <= 0) & (cover.cover_m(x, y, "forest") <= 0)
            ii, jj = ii[seen], jj[seen]
        X = self._nodes_e_m(ii, jj, nom.ellipsoid)
        uv, z = self.camera.project_points(nom, X)
        cam = self.camera
        inside = (np.isfinite(uv).all(axis=1) & (z > 0) & (uv[:, 0] > 2) & (uv[:, 1] > 2)
                  & (uv[:, 0] < cam.width_px - 3) & (uv[:, 1] < cam.height_px - 3))
        ids = ((ii[inside] + 2**24) * 2**25 + (jj[inside] + 2**24)).astype(np.int64)  # non-negative
        n_obs = np.array([self.count.get(int(i), 0) + 1 for i in ids], np.int64)
        for i in ids.tolist():
            self.count[i] = self.count.get(i, 0) + 1
        order = np.argsort(ids)
        uv = uv[inside][order]
        if self.noise_px > 0:
            uv = uv + self.noise_px * self.rng.standard_normal(uv.shape)
        return ids[order], uv, n_obs[order]

    def _nodes_e_m(self, ii, jj, ellipsoid) -> np.ndarray:
        """ECEF points (N, 3) of the map nodes ``(ii, jj)`` (N,) at their map heights."""
        h = self.map.node_heights(ii, jj)
        lat, lon = self.map.terrain.plane_to_geodetic(ii * self.map.spacing_m, jj * self.map.spacing_m)
        return np.column_stack(earth.geodetic_to_ecef(lat, lon, h, ellipsoid))

    def points_e_m(self, ids, ellipsoid) -> np.ndarray:
        """The true points (N, 3) ECEF of the ids ``observe`` returned (the scoring's truth)."""
        ids = np.asarray(ids, np.int64)
        return self._nodes_e_m(ids // 2**25 - 2**24, ids % 2**25 - 2**24, ellipsoid).reshape(-1, 3)


class CameraAiding:
    """Aiding source of :func:`oins.fusion.filter.run_filter`: camera frames at ``times_s``.

    Parameters
    ----------
    times_s : (M,) frame times
    camera : NominalCamera, the estimator's (nominal) camera
    height_map : the onboard map (``height_m``, ``slope``)
    cfg : FilterConfig
    observe : ``(t_s, predict) -> (ids, uv, n_obs)``: the front end on the frame of ``t_s``
        (rendered by the simulator), steered by ``predict`` (``None`` for the exact test mode)
    max_missed : frames a landmark's track may go unseen before the landmark is dropped
    on_close : called by :meth:`close` at the end of the run (e.g. to stop the frame producer)
    steer : predict the tracks' pixels for ``observe`` (False: a replay on recorded tracks,
        whose windows were steered in the original run; the filter's rows are the same)

    Attributes
    ----------
    landmarks : :class:`LandmarkMap` of every landmark used (complete after :meth:`finish`)
    integrity : :class:`oins.fusion.integrity_events.IntegrityLog` of the fading-vision events
    fade : the :class:`VisionFadeDetector`
    """

    kind = "cam"

    def __init__(self, times_s, camera: NominalCamera, height_map, cfg, observe, max_missed: int = 3,
                 on_close=None, steer: bool = True):
        self.times_s = np.asarray(times_s, float)
        self._on_close = on_close
        self.frame_source = None  #: the FrameSource of the frames, for the run's timing (or None)
        self.camera = camera
        self.map = height_map
        self.cfg = cfg
        self.observe = observe
        self.max_missed = int(max_missed)
        self.predictor = MapPredictor(camera, height_map) if steer else None
        L = cfg.max_landmarks
        self.slot_track = np.full(L, -1, np.int64)  # track id per slot (-1: free)
        self.slot_last = np.zeros(L, np.int64)  # frame index of the last observation
        self.slot_bad = np.zeros(L, np.int64)  # consecutive rejections
        self.slot_first = np.zeros(L)  # time of the first observation (the landmark's start), s
        self.slot_tlast = np.zeros(L)  # time of the last observation used, s
        self.slot_nobs = np.zeros(L, np.int64)  # frames whose rows for it were used
        self.known: dict[int, np.ndarray] = {}  # "known points" baseline: slot -> point
        self.landmarks: LandmarkMap | None = None
        self.map_grid: MapErrorGrid | None = None  #: the map-error field's lattice (when it is on)
        self.fade = VisionFadeDetector(cfg.fade_min_tracks, cfg.fade_frames)
        self.integrity = self.fade.integrity
        self._filt = None
        self.frame = -1
        self.stats = {"landmarks_started": 0, "landmarks_dropped_lost": 0, "landmarks_dropped_rejected": 0,
                      "frames_without_landmarks": 0}
        self.active_count: list[int] = []
        self.ms_rows: list[float] = []  # wall time of the camera rows per frame, ms
        self.cpu_ms_rows: list[float] = []  # and this thread's CPU time (what a loaded machine does not inflate)

    def blocks(self) -> dict:
        cfg = self.cfg
        out = {"landmark_e_m": np.zeros((cfg.max_landmarks, 3))} if cfg.camera_landmarks == "states" else {}
        if out and cfg.map_bias_sigma_m > 0.0:  # the map's error field: node slots (oins.fusion.map_field)
            out.update(map_bias_m=np.zeros(cfg.map_field_nodes), map_node=np.full((cfg.map_field_nodes, 2), FREE))
        if cfg.camera_calibration:
            b = math.radians(cfg.boresight_sigma_deg)
            out.update(cam_intr_px=np.zeros(3), cam_R=np.eye(3),
                       P_calib=np.diag([cfg.focal_sigma_px, cfg.principal_point_sigma_px,
                                        cfg.principal_point_sigma_px, b, b, b]) ** 2,
                       calib_psd=np.zeros(6))
        return out

    def close(self) -> None:
        if self._on_close is not None:
            self._on_close()
            self._on_close = None

    # -- one frame -------------------------------------------------------------------------
    def update(self, t_s: float, filt, apply) -> None:
        self.frame += 1
        self._filt = filt
        nom = filt.nominal
        if self.landmarks is None:
            self.landmarks = LandmarkMap(nom.ellipsoid)
        steer = self.predictor is not None and self.predictor.frames
        ids, uv, n_obs = self.observe(t_s, self.predictor.predictor(nom) if steer else None)
        t0, c0 = time.perf_counter(), time.thread_time()
        states = self.cfg.camera_landmarks == "states"
        pos = {int(i): j for j, i in enumerate(ids.tolist())}
        seen = [(s, pos[int(tr)]) for s, tr in enumerate(self.slot_track.tolist()) if tr >= 0 and int(tr) in pos]
        if seen:
            self.slot_last[np.array([u[0] for u in seen])] = self.frame
        every = self.cfg.landmark_update_every
        used = [u for u in seen if (u[0] + self.frame) % every == 0]
        if used:
            slots = np.array([u[0] for u in used])
            obs = np.array([u[1] for u in used])
            known = None if states else np.stack([self.known[int(s)] for s in slots])
            rows = CameraRows(self.camera, slots, uv[obs], self.cfg.pixel_sigma_px, known_e_m=known)
            info = apply([rows], [np.repeat(ids[obs], 2)])
            rejected = {int(slots[i // 2]) for kind, i, _ in info.rejected if kind == "cam"}
            for s in slots.tolist():
                self.slot_bad[s] = self.slot_bad[s] + 1 if s in rejected else 0
                if s not in rejected:
                    self.slot_nobs[s] += 1
                    self.slot_tlast[s] = float(t_s)
            n_rows = int(info.used.get("cam", 0))
        else:
            self.stats["frames_without_landmarks"] += 1
            n_rows = 0
        self.fade.step(float(t_s), int(np.sum(np.asarray(n_obs) >= 2)), n_rows)
        # drop: tracks lost, or rejected in two frames running
        for s in np.flatnonzero(self.slot_track >= 0).tolist():
            lost = self.frame - self.slot_last[s] > self.max_missed
            bad = self.slot_bad[s] >= 2
            if lost or bad:
                self._drop(filt, s, END_LOST if lost else END_REJECTED)
                self.stats["landmarks_dropped_lost" if lost else "landmarks_dropped_rejected"] += 1
        self._births(filt, ids, uv, n_obs, float(t_s))
        if self.predictor is not None:
            self.predictor.add(float(t_s), filt.nominal)
        self.active_count.append(int(np.sum(self.slot_track >= 0)))
        self.ms_rows.append(1e3 * (time.perf_counter() - t0))
        self.cpu_ms_rows.append(1e3 * (time.thread_time() - c0))

    def timing(self) -> dict:
        """Mean cost of the camera rows per frame (all but the front end's observation), wall and CPU, ms."""
        mean = lambda v: float(np.mean(v)) if v else 0.0  # noqa: E731
        return {"camera_rows_ms_per_frame": mean(self.ms_rows), "camera_rows_cpu_ms_per_frame": mean(self.cpu_ms_rows)}

    def _record(self, filt, s: int, end: int) -> None:
        """Add landmark ``s`` to :attr:`landmarks` with the filter's estimate and covariance (ECEF)."""
        link = None
        if self.cfg.camera_landmarks == "states":
            nom = filt.nominal
            cols = nom.landmark_cols([s])[0]
            X, P = nom.landmark_e_m[s], filt.P[np.ix_(cols, cols)]
            cal = nom.block("calib")
            if self.cfg.refine_landmarks and cal.stop > cal.start:
                link = CalibrationLink.from_filter(filt.P[cols, cal], filt.P[cal, cal], nom.cam_intr_px, nom.cam_R)
        else:
            X, P = self.known[s], np.full((3, 3), np.nan)
        self.landmarks.add(self.slot_track[s], s, self.slot_first[s], self.slot_tlast[s], self.slot_nobs[s], end, X, P,
                           calib=link)

    def _drop(self, filt, s: int, end: int) -> None:
        self._record(filt, s, end)
        if self.cfg.camera_landmarks == "states":
            filt.drop_landmark(s)
        self.known.pop(s, None)
        self.slot_track[s] = -1
        self.slot_bad[s] = 0

    def finish(self) -> None:
        """Record the landmarks still in use at the end of the run (their slots stay as they are)."""
        if self._filt is None:
            return
        live = np.flatnonzero(self.slot_track >= 0)
        first = len(self.landmarks)
        for s in live.tolist():
            self._record(self._filt, s, END_ACTIVE)
        self.landmarks.final_ids = np.arange(first, len(self.landmarks))
        if self.cfg.camera_landmarks == "states" and live.size:
            cols = self._filt.nominal.landmark_cols(live).reshape(-1)
            self.landmarks.final_P_e_m2 = self._filt.P[np.ix_(cols, cols)].copy()
        nom = self._filt.nominal
        cal = nom.block("calib")
        if self.cfg.refine_landmarks and cal.stop > cal.start:
            self.landmarks.refine_with_calibration(nom.cam_intr_px, nom.cam_R, self._filt.P[cal, cal])
        self._filt = None

    def _births(self, filt, ids, uv, n_obs, t_s: float) -> None:
        cfg = self.cfg
        free = np.flatnonzero(self.slot_track < 0)
        if not free.size or not len(ids):
            return
        cam = self.camera
        m = cfg.landmark_margin_px
        taken = set(self.slot_track[self.slot_track >= 0].tolist())
        cand = np.flatnonzero((n_obs >= cfg.landmark_min_obs) & (uv[:, 0] > m) & (uv[:, 1] > m)
                              & (uv[:, 0] < cam.width_px - 1 - m) & (uv[:, 1] < cam.height_px - 1 - m)
                              & np.array([int(i) not in taken for i in ids.tolist()], bool))
        if not cand.size:
            return
        # spread: a 4 x 3 grid of cells; fill the emptiest cells first, longest tracks first
        gx, gy = 4, 3
        cell = lambda p: (np.minimum((p[:, 0] / cam.width_px * gx).astype(int), gx - 1)  # noqa: E731
                          + gx * np.minimum((p[:, 1] / cam.height_px * gy).astype(int), gy - 1))
        occupancy = np.zeros(gx * gy, int)
        live = np.flatnonzero(self.slot_track >= 0)
        pos = {int(i): j for j, i in enumerate(ids.tolist())}
        seen_now = [pos[int(t)] for t in self.slot_track[live].tolist() if int(t) in pos]
        if seen_now:
            np.add.at(occupancy, cell(uv[seen_now]), 1)
        c_cell = cell(uv[cand])
        order = cand[np.lexsort((-n_obs[cand], occupancy[c_cell]))]
        # at most a few per frame, the emptiest cells first; the map intersection for all of them at once
        picks = []
        occ = occupancy.copy()
        cell_of = dict(zip(cand.tolist(), c_cell.tolist()))
        for j in order.tolist():
            if len(picks) >= 2 * min(cfg.landmark_births_per_frame, len(free)):
                break
            cj = cell_of[j]
            if occ[cj] > occ.min() + 1:
                continue
            occ[cj] += 1
            picks.append(j)
        if not picks:
            return
        nom = filt.nominal
        if nom.n_map and self.map_grid is None:  # the field's lattice, anchored at the first start
            self.map_grid = MapErrorGrid(nom.nav.lat_rad, nom.nav.lon_rad, cfg.map_bias_correlation_m, nom.ellipsoid)
        ground = self.map if not nom.n_map else CorrectedMap(self.map, nom, self.map_grid)
        X, ok = intersect_map(cam, nom, uv[picks], ground, tol_m=1e-4)
        lat, lon, _ = earth.ecef_to_geodetic(X[:, 0], X[:, 1], X[:, 2], nom.ellipsoid)
        sE, sN = self.map.slope(np.atleast_1d(lat), np.atleast_1d(lon))
        births = 0
        for q, j in enumerate(picks):
            if births >= min(cfg.landmark_births_per_frame, len(free)):
                break
            if not ok[q]:
                continue
            s = int(free[births])
            slope = (float(sE[q]), float(sN[q]))
            if cfg.camera_landmarks == "states":
                terms = None
                if nom.n_map:  # the cell's nodes become states (value 0 where new: X is unchanged)
                    ij, w = self.map_grid.corners(np.atleast_1d(lat)[q], np.atleast_1d(lon)[q])
                    node = ensure_nodes(filt, self.map_grid, ij[0], cfg.map_bias_sigma_m, self.stats)
                    terms = (filt.nominal.block("map").start + node, w[0])
                filt.start_landmark(s, X[q], lambda P, n, act, s=s, u=uv[j], sl=slope, mt=terms: initialize_landmark(
                    P, n, cam, s, u, act, sl, cfg.pixel_sigma_px, cfg.map_sigma_m, map_height_m=self.map.height_m,
                    map_terms=mt))
            else:
                self.known[s] = X[q]
            self.slot_track[s] = int(ids[j])
            self.slot_last[s] = self.frame
            self.slot_bad[s] = 0
            self.slot_first[s] = self.slot_tlast[s] = t_s
            self.slot_nobs[s] = 0
            births += 1
            self.stats["landmarks_started"] += 1

    def summary(self) -> dict:
        out = dict(self.stats)
        out["mean_active_landmarks"] = float(np.mean(self.active_count)) if self.active_count else 0.0
        out["fades"] = self.fade.summary()
        return out


__all__ = ["CameraAiding", "MapPredictor", "ExactFrontEnd"]


def onboard_map(ctx):
    """The run's onboard height map (``[height_map]``), over the renderer's terrain when there is one.

    The map's error field is fixed by the terrain seed: the same database for every flight over it.
    """
    from oins.terrain.onboard_map import OnboardHeightMap
    from oins.terrain.tiles import TerrainModel

    if "height_map" in ctx.products:
        return ctx.products["height_map"]
    renderer = ctx.products.get("renderer")
    terrain = renderer.terrain if renderer is not None else TerrainModel.from_scenario(ctx.scenario)
    hm = OnboardHeightMap.for_terrain(terrain, ctx.scenario.height_map)
    ctx.products["height_map"] = hm
    return hm


def _truth_pose(truth):
    from oins.fusion.measurements import Nominal
    from oins.fusion.strapdown import state_from_truth

    def pose(t_s: float):
        i = int(np.argmin(np.abs(truth.t_s - t_s)))
        return Nominal(state_from_truth(truth, i), truth.ellipsoid)

    return pose


def camera_aiding(ctx, height_map):
    """The :class:`CameraAiding` of the run, the front end's scorer and the landmarks' truth
    (``LandmarkMap -> (truth (N, 3), birth-frame truth (N, 3) or None)`` ECEF, evaluation only:
    :func:`oins.scenarios.mapping.truth_from_features`); (None, None, None) without a camera."""
    from oins.render.camera import PinholeCamera
    from oins.vision.config import VisionConfig

    sc = ctx.scenario
    cfg = sc.filter.with_noise_scaled()
    if sc.camera is None or not cfg.camera:
        return None, None, None
    nominal = NominalCamera.from_camera(PinholeCamera.from_config(sc.camera))
    vcfg = sc.vision or VisionConfig()
    rate = vcfg.frame_rate_hz or sc.camera.frame_rate_hz
    from oins.vision.frontend import frame_times

    times = frame_times(ctx.truth, rate, vcfg.max_frames)
    if cfg.camera_measurements == "exact":
        renderer = ctx.products.get("renderer")
        true_cam = NominalCamera.from_camera(renderer.camera if renderer is not None
                                             else PinholeCamera.true_from_config(sc.camera))
        efe = ExactFrontEnd(_truth_pose(ctx.truth), true_cam, height_map, noise_px=sc.filter.exact_pixel_noise_px,
                            rng=ctx.rng("camera.exact"))
        return (CameraAiding(times, nominal, height_map, cfg, lambda t, predict: efe.observe(t)), None,
                lambda lmap: (efe.points_e_m([r.track_id for r in lmap.records], ctx.truth.ellipsoid), None))
    from oins.scenarios.frame_source import FrameSource
    from oins.vision.frontend import FrontEndScorer, TruthCaster

    from oins.vision.stage import feature_writer

    renderer = ctx.products["renderer"]
    tracker = vcfg.tracker()
    caster = TruthCaster(renderer, renderer.camera)
    # features.parquet is written frame by frame (the whole route's rows would be 0.6 GB held)
    # and the scorer forgets the dead tracks (the tracker's die after max_missed frames unseen)
    scorer = FrontEndScorer(renderer.camera, caster, vcfg.sigma_px, sink=feature_writer(ctx.out_dir / "features"),
                            forget_after_frames=vcfg.max_missed + 2)
    truth = ctx.truth
    depth = caster.source != "raycast"  # the scorer's truth needs the depth buffer only without the ray caster

    if renderer.cache_only:  # a replay that reruns the front end: every frame must be cached
        missing = renderer.uncached_times(truth, times, depth=depth)
        if missing:
            raise InputError(f"{renderer.frame_cache.root if renderer.frame_cache is not None else 'no frame cache'}: "
                             f"{len(missing)} of the run's {len(times)} frames are not cached (the first at t = "
                             f"{missing[0]:g} s); rerunning the front end renders nothing: fly the run again with "
                             f"this --frame-cache, or replay with --frontend recorded")
    # the simulator renders the frames ahead in a thread of its own (render/prefetch.py), two
    # threads when they are all cached (decoding and the sensor chain: scenarios/frame_source.py)
    frames = FrameSource(renderer, truth, times, depth=depth)

    trim_every = max(1, round(HEAP_RELEASE_S * float(renderer.camera_config.frame_rate_hz)))

    def observe(t_s, predict):
        # the simulator's frame: the estimator uses only its image
        fr = frames.get(float(t_s))
        if frames.delivered % trim_every == 0:
            heap.release()  # the frames' freed arrays stay resident otherwise (oins.heap)
        t0 = time.perf_counter()
        ft = tracker.step(fr.rgb, float(t_s), predict=predict if vcfg.predict else None)
        scorer.add(fr, ft.ids, ft.uv, 1e3 * (time.perf_counter() - t0), n_obs=ft.n_obs)
        return ft.ids, ft.uv, ft.n_obs

    from oins import io
    from oins.scenarios.mapping import TRUTH_COLUMNS, truth_from_features

    def landmark_truth(lmap):  # read back from features.parquet (closed by finish_camera first)
        return truth_from_features(lmap, io.iter_table(scorer.sink.paths[0], TRUTH_COLUMNS))

    cam = CameraAiding(times, nominal, height_map, cfg, observe, max_missed=vcfg.max_missed, on_close=frames.close)
    cam.frame_source = frames  # for the run's timing: how long the loop waited on the renderer
    return cam, scorer, landmark_truth


#: File of a run with what a replay needs besides the sensor logs (:mod:`oins.scenarios.replay`).
REPLAY_RECORD = "replay.json"


def write_replay_record(ctx, nav0) -> None:
    """``replay.json``: the filter's initial state (exact floats), the run's requested
    duration and truth rate (so that a replay's scoring regenerates the same truth grid), and
    the digest of the terrain and render code (``terrain_code``: a replay rebuilds the onboard
    map with today's code, which must be the code the run's frames came from)."""
    from oins import io
    from oins.render.cache import code_digest

    io.write_json(ctx.out_dir / REPLAY_RECORD, {
        "initial_state": {"lat_rad": float(nav0.lat_rad), "lon_rad": float(nav0.lon_rad), "h_m": float(nav0.h_m),
                          "v_n_mps": [float(v) for v in nav0.v_n_mps],
                          "q_nb_wxyz": [float(q) for q in nav0.q_nb_wxyz]},
        "duration_s": ctx.duration_s,
        "truth_rate_hz": ctx.truth_rate_hz,
        "terrain_code": code_digest(),
    })


def stage_navigation(ctx) -> None:
    """Stage ``filter``: the tightly coupled filter with the camera and radar-altimeter rows,
    in one loop with the front end; ``nav.csv``, ``features.parquet``, ``replay.json``,
    ``metrics["filter"]``, ``metrics["vision"]``."""
    from oins.fusion.filter_stage import initial_state, run_scenario_filter, write_outputs
    from oins.fusion.radalt_model import RadarAltimeterAiding

    sc = ctx.scenario
    cfg = sc.filter
    if cfg is None:
        return
    if sc.imu is None or "imu" not in ctx.products or "gnss" not in ctx.products:
        log.warning("[filter] skipped: it needs the [imu] and [gnss] sections")
        return
    aiding = []
    want_cam = sc.camera is not None and cfg.camera
    want_radalt = cfg.radar_altimeter and "radar_altimeter" in ctx.products
    hm = onboard_map(ctx) if (want_cam or want_radalt) else None
    cam, scorer, landmark_truth = camera_aiding(ctx, hm) if want_cam else (None, None, None)
    if cam is not None:
        aiding.append(cam)
    if want_radalt:
        aiding.append(RadarAltimeterAiding(ctx.products["radar_altimeter"], hm, cfg.with_noise_scaled()))
    nav0 = initial_state(sc, ctx.truth, ctx.rng)
    write_replay_record(ctx, nav0)
    try:
        with streamed_features(scorer):
            res, err, nz, stride = run_scenario_filter(sc, ctx.truth, ctx.products, ctx.rng, ctx.progress("filter"),
                                                       aiding=aiding, nav0=nav0)
    finally:
        for a in aiding:
            getattr(a, "close", lambda: None)()
    ctx.products["filter"] = res
    write_outputs(ctx, res, err, nz, stride, aiding=aiding)
    finish_camera(ctx, cam, scorer, landmark_truth)


@contextlib.contextmanager
def streamed_features(scorer):
    """Around the flight: if it fails, the features log being streamed is dropped (nothing
    half-written is left)."""
    try:
        yield
    except BaseException:
        if scorer is not None and scorer.sink is not None:
            scorer.sink.abort()
        raise


def finish_camera(ctx, cam, scorer, landmark_truth) -> None:
    """After the filter: the landmarks (``landmarks.csv``/``.geojson``, ``metrics["mapping"]``),
    the camera's summary, and with a front end (``scorer``) ``features.parquet`` and
    ``metrics["vision"]``; the three are :func:`camera_aiding`'s (None without a camera)."""
    sc = ctx.scenario
    vres = None
    if scorer is not None:  # first: the landmarks' truth is read from the features log
        from oins.vision.stage import write_features

        vres = scorer.result(prediction="filter (closed loop)", frame_rate_hz=float(1.0 / np.median(np.diff(cam.times_s)))
                             if len(cam.times_s) > 1 else 0.0)
        if scorer.sink is not None:
            scorer.sink.close()
        else:
            write_features(ctx.out_dir / "features", vres)
    if cam is not None:
        from oins.fusion.landmark_map import LandmarkMap
        from oins.scenarios.mapping import score_landmarks, write_landmarks

        cam.finish()
        lmap = cam.landmarks if cam.landmarks is not None else LandmarkMap(ctx.truth.ellipsoid)
        truth_lm, birth_lm = landmark_truth(lmap)
        mapping, err_lm, nees_lm = score_landmarks(lmap, truth_lm)
        keys = ("horizontal_error_95_m", "horizontal_error_median_m", "vertical_error_95_m", "nees")
        if birth_lm is not None:  # against one frame's hit, the truth's noise included (for comparison)
            born, _, _ = score_landmarks(lmap, birth_lm)
            mapping["birth_frame_truth"] = {k: born[k] for k in keys if k in born}
        refined = sum(r.X_recorded_e_m is not None for r in lmap.records)
        mapping["refined_with_calibration"] = refined
        if refined:  # the map as the filter left each landmark, for comparison
            before, _, _ = score_landmarks(lmap.as_recorded(), truth_lm)
            mapping["as_recorded"] = {k: before[k] for k in keys if k in before}
        write_landmarks(ctx.out_dir, lmap, err_lm, nees_lm, {"scenario": sc.name, "seed": ctx.seed})
        ctx.metrics["mapping"] = mapping
        ctx.products["landmarks"] = lmap
        ctx.metrics["filter"]["camera"] = cam.summary()
        timing = ctx.metrics.setdefault("timing", {})
        timing.update(cam.timing())
        src = cam.frame_source
        if src is not None and src.delivered:  # the loop's wait on the render thread
            timing["render_wait_ms_per_frame"] = 1e3 * src.waited_s / src.delivered
    if vres is not None:
        figures = dict(vres.metrics)
        ctx.metrics.setdefault("timing", {})["vision_ms_per_frame"] = figures.pop("ms_per_frame")
        ctx.metrics["vision"] = figures
        ctx.products["vision"] = vres
