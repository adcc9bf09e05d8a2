"""``oins replay``: the estimator run again on the sensor logs a finished run recorded.

A run folder of ``oins fly`` holds what the aircraft's sensors gave the estimator:
``imu.parquet`` (increments), ``gnss.parquet`` (the receiver's per-satellite outputs),
``baro.parquet``, ``radalt.parquet``, ``features.parquet`` (the front end's pixel
measurements: track ids, pixels, observation counts per frame), ``scenario.json`` (the
scenario as flown, whose ``[filter]`` section is the estimator's configuration) and
``replay.json`` (the filter's initial state as the alignment gave it, and the run's
requested duration and truth rate). :func:`replay` feeds them to the same filter loop as
``oins fly`` (:func:`oins.fusion.filter_stage.run_scenario_filter` with the camera and
radar-altimeter aiding of :mod:`oins.scenarios.navigation`) without simulating a sensor or
rendering a frame, and writes ``nav.csv``, ``filter_rejections.csv``, ``estimate.tum``,
``truth.tum``, ``track.geojson``, ``track.kml``, ``scenario.json`` and ``metrics.json`` into
its own folder (default ``RUN_DIR/replay/``).

Design points:

- **Recorded tracks by default.** In the closed loop the front end's search windows were
  steered by the filter's predicted pose. A replay feeds the filter the recorded pixel
  measurements, as a real flight log holds them: with nothing changed it is exact (the same
  figures, bit for bit); with a changed ``[filter]`` setting the tracks are still those that
  the ORIGINAL filter steered (a different filter would have steered the windows a little
  differently, and may have got other matches). The front end's own figures
  (``metrics["vision"]``) are carried over unchanged; the landmarks are the replayed
  filter's: ``landmarks.csv`` / ``.geojson`` and ``metrics["mapping"]`` are the replay's,
  scored against the truth columns of the run's ``features`` log (carried over when the log
  has none).
- **Or the front end rerun on the run's frames** (``frontend="rerun"``, ``oins replay
  --frontend rerun``): the camera's frames are read from the frame cache the run filled
  (``--frame-cache``, else the folder the run recorded in ``metrics.timing.frame_cache.dir``,
  else the default), with the image chain after the cache (sensor noise, blur, JPEG) applied
  again from the same seed, and the front end runs in the loop with the replayed filter as
  in ``oins fly``: ``[vision]`` overrides are then allowed too, and ``features.parquet``,
  ``landmarks.csv``, ``metrics["vision"]`` and ``metrics["mapping"]`` are the replay's.
  Nothing is rendered: a frame missing from the cache refuses the replay before anything is
  written. With nothing changed it reproduces the run bit for bit as well.
- **What is not simulated.** The onboard height map is rebuilt from the scenario (it is
  the aircraft's database, a pure function of the terrain seed, as in the run) with this
  oins's terrain code: a run whose ``replay.json`` ``terrain_code`` (the digest of the terrain
  and render modules it flew with) is another, or missing (older runs), is refused when the
  replay uses the map (camera or radar-altimeter rows), because its tracks came from frames
  of other ground than the map it would be given (a replay of a seed-male-water run across
  the forced covers' change raised a false spoofing alarm). ``accept_terrain_change=True``
  (``--accept-terrain-change``) replays it anyway, logs a warning and marks
  ``metrics["replay"]["terrain_code_changed"]``. The GNSS
  satellite columns from the scenario's almanacs (the receiver's own); the epochs and camera
  frame times from the configured rates over the run's clock. Nothing is drawn at random.
- **Truth for scoring only.** The errors, NEES and outage segments of ``metrics["filter"]``
  need the truth: it is regenerated from the route (the waypoint generator, a fraction of a
  second for a short run) and read by the scoring code only. Runs flown on a recorded
  trajectory (``oins fly --trajectory``) are refused: their truth is not in the folder.
- **Overrides.** ``--set filter.KEY=VALUE`` (the estimator's settings; with the front end
  rerun also ``vision.KEY=VALUE``); the initial
  state stays the recorded one even when ``initial_position_sigma_m`` changes (in a new
  flight that sigma also scales the simulated initial error).
- **Bad input** (no folder, no ``metrics.json``, a missing or truncated log, an override
  that is not a ``[filter]`` key, the output folder inside nothing writable) raises an
  :class:`oins.errors.OinsError` naming the file or key before anything is written.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from oins import io
from oins.errors import DataFormatError, InputError, ScenarioError

log = logging.getLogger(__name__)

#: Default output folder of a replay, inside the run folder.
REPLAY_DIR = "replay"
#: Main figures compared after a replay (keys of :data:`oins.scenarios.runfiles.MAIN_FIGURES`).
FILTER_FIGURES = ("filter_horizontal_rms_m", "filter_horizontal_95_m", "filter_horizontal_max_m",
                  "filter_horizontal_final_m", "filter_vertical_95_m", "filter_velocity_rms_mps",
                  "filter_attitude_rms_deg", "filter_nees_mean")


class RecordedFrontEnd:
    """The front end's recorded outputs per frame, as :class:`~oins.scenarios.navigation.CameraAiding`
    asks for them: ``observe(t_s, predict) -> (ids (N,) int64, uv (N, 2) px, n_obs (N,) int64)``.

    ``predict`` (the filter's prediction windows) is ignored: the tracks are those of the
    original run. A frame with no row gives empty arrays.
    """

    def __init__(self, columns, data):
        c = {n: data[:, columns.index(n)] for n in ("t_s", "track_id", "u_px", "v_px", "n_obs")}
        key = np.round(c["t_s"] * 1e6).astype(np.int64)
        order = np.argsort(key, kind="stable")  # the rows of a frame keep their recorded order
        key = key[order]
        self._key, self._start = np.unique(key, return_index=True)
        self._ids = c["track_id"][order].astype(np.int64)
        self._uv = np.column_stack([c["u_px"], c["v_px"]])[order]
        self._n_obs = c["n_obs"][order].astype(np.int64)
        self._end = np.append(self._start[1:], len(key))

    def observe(self, t_s: float, predict=None):
        i = int(np.searchsorted(self._key, int(round(t_s * 1e6))))
        if i >= len(self._key) or self._key[i] != int(round(t_s * 1e6)):
            return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64)
        a, b = self._start[i], self._end[i]
        return self._ids[a:b], self._uv[a:b], self._n_obs[a:b]


class RecordedRun:
    """A finished run folder, checked for a replay: scenario (with overrides), logs, records.

    Every check runs here, before any output is written (:func:`open_run`).
    """

    def __init__(self, path: Path, scenario, metrics: dict, record: dict, tables: dict, overrides: list[str],
                 terrain_code_changed: bool = False):
        self.path = path
        self.terrain_code_changed = terrain_code_changed
        self.scenario = scenario
        self.metrics = metrics
        self.record = record
        self.tables = tables  # stem -> (columns, data)
        self.overrides = overrides

    @property
    def duration_s(self) -> float:
        return float(self.metrics["duration_s"])


def _read_json(path: Path, what: str) -> dict:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: missing ({what})") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataFormatError(path, None, f"not a readable JSON file ({what}): {exc}") from None
    if not isinstance(obj, dict):
        raise DataFormatError(path, None, f"expected a JSON object ({what})")
    return obj


#: What a replay may feed the filter: the recorded tracks, or the front end rerun on cached frames.
FRONTENDS = ("recorded", "rerun")


def _check_overrides(overrides: Sequence[str], frontend: str = "recorded") -> None:
    from oins.scenarios.schema import parse_override

    sections = ("filter", "vision") if frontend == "rerun" else ("filter",)
    for text in overrides:
        parts, _ = parse_override(text)
        if parts[0] not in sections or len(parts) < 2:
            allowed = ("the estimator's [filter] keys (filter.KEY=VALUE) and, with --frontend rerun, the front "
                       "end's [vision] keys")
            raise ScenarioError(f"--set {text}: a replay changes only {allowed}; '{'.'.join(map(str, parts))}' "
                                f"is not one")


def _log(run: Path, stem: str, required: tuple[str, ...], allow_empty: bool = False,
         extra: tuple[str, ...] | None = None):
    """``(path, columns, data)`` of log ``stem``: the ``required`` columns and those of ``extra``
    the log has (``extra=None``: every column)."""
    p = io.table_path(run / stem)
    if p is None:
        raise InputError(f"{run / (stem + '.parquet')}: missing (the replay needs the run's {stem} log)")
    cols, data = io.read_table(p, columns=None if extra is None else tuple(required) + tuple(extra))
    absent = [c for c in required if c not in cols]
    if absent:
        raise DataFormatError(p, None, f"missing columns {absent}")
    if len(data) == 0 and not allow_empty:
        raise DataFormatError(p, None, "no rows (truncated log?)")
    if not np.isfinite(data[:, cols.index("t_s")]).all():
        raise DataFormatError(p, None, "non-finite t_s")
    return p, cols, data


def _covers(p: Path, t_last: float, duration_s: float, step_s: float) -> None:
    """A log must reach the run's end (a shorter one was cut off)."""
    if not t_last >= duration_s - step_s - 1e-6:
        raise DataFormatError(p, None, f"ends at {t_last:g} s, the run lasted {duration_s:g} s (truncated log?)")


def open_run(run_dir: str | Path, overrides: Sequence[str] = (), frontend: str = "recorded",
             accept_terrain_change: bool = False) -> RecordedRun:
    """Check a finished run folder for a replay and read what the estimator needs.

    ``accept_terrain_change``: replay a run flown with other terrain or render code (module
    docstring) instead of refusing it.

    Raises
    ------
    InputError, DataFormatError, ScenarioError : one line naming the folder, file or key.
    """
    from oins.scenarios.navigation import REPLAY_RECORD
    from oins.scenarios.schema import apply_overrides, parse_scenario

    run = Path(run_dir)
    if not run.is_dir():
        raise InputError(f"{run}: no such run folder")
    if not (run / "metrics.json").is_file():
        raise InputError(f"{run}: not a finished run folder (no metrics.json)")
    if frontend not in FRONTENDS:
        raise InputError(f"--frontend {frontend}: expected one of {', '.join(FRONTENDS)}")
    overrides = list(overrides)
    _check_overrides(overrides, frontend)
    metrics = _read_json(run / "metrics.json", "the run's figures")
    if "trajectory" in metrics:
        raise InputError(f"{run}: flown on a recorded trajectory (oins fly --trajectory): its truth is not in the "
                         f"run folder, so a replay cannot score it")
    if not isinstance(metrics.get("duration_s"), (int, float)) or not isinstance(metrics.get("filter"), dict):
        raise DataFormatError(run / "metrics.json", None, "no 'duration_s' or 'filter' figures: the run had no "
                                                          "filter to replay")
    data = _read_json(run / "scenario.json", "the scenario as flown")
    source = str(run / "scenario.json")
    for text in overrides:  # a section the run left at its defaults is written as null
        section = text.split(".", 1)[0].strip()
        if section in data and data[section] is None:
            data[section] = {}
    touched = apply_overrides(data, overrides, source) if overrides else None
    sc = parse_scenario(data, source, touched)
    if sc.filter is None or sc.imu is None or sc.gnss is None:
        raise ScenarioError(f"{source}: a replay needs the run's [filter], [imu] and [gnss] sections")
    rec = _read_json(run / REPLAY_RECORD, "the filter's initial state; runs of older oins lack it: fly again")
    st = rec.get("initial_state")
    try:
        ok = (isinstance(st, dict) and all(math.isfinite(float(st[k])) for k in ("lat_rad", "lon_rad", "h_m"))
              and len(st["v_n_mps"]) == 3 and len(st["q_nb_wxyz"]) == 4)
    except (KeyError, TypeError, ValueError):
        ok = False
    if not ok:
        raise DataFormatError(run / REPLAY_RECORD, None, "key 'initial_state': expected lat_rad, lon_rad, h_m, "
                                                         "v_n_mps (3), q_nb_wxyz (4)")
    changed = _terrain_code_changed(run, rec, sc, accept_terrain_change)
    if sc.filter.camera_measurements == "exact" and sc.camera is not None and sc.filter.camera:
        raise ScenarioError(f"{source}: key 'filter.camera_measurements': a replay needs recorded tracks "
                            f"(\"tracker\"); the \"exact\" test mode records none")
    D = float(metrics["duration_s"])
    tables = {}
    p, c, d = _log(run, "imu", ("t_s", "dt_s", "dtheta_x_rad", "dv_x_mps"))
    _covers(p, float(d[-1, 0]), D, float(np.max(d[:, 1])))
    tables["imu"] = (c, d)
    p, c, d = _log(run, "gnss", ("t_s", "system", "prn", "pr_m", "flags"))
    _covers(p, float(np.max(d[:, 0])), D, 1.0 / sc.gnss.rate_hz)
    tables["gnss"] = (c, d)
    if sc.baro is not None or sc.imu.vertical == "baro":
        p, c, d = _log(run, "baro", ("t_s", "h_baro_m"))
        _covers(p, float(d[-1, 0]), D, 1.0 / (sc.baro.rate_hz if sc.baro else 1.0))
        tables["baro"] = (c, d)
    if sc.radar_altimeter is not None:
        p, c, d = _log(run, "radalt", ("t_s", "range_m", "valid"))
        _covers(p, float(d[-1, 0]), D, 1.0 / sc.radar_altimeter.rate_hz)
        tables["radalt"] = (c, d)
    if sc.camera is not None and sc.filter.camera:
        from oins.scenarios.mapping import TRUTH_COLUMNS

        # the front end's outputs and the landmarks' truth: not the whole log (5.6 M rows on the seed route)
        p, c, d = _log(run, "features", ("t_s", "frame", "track_id", "u_px", "v_px", "n_obs"),
                       allow_empty=True, extra=TRUTH_COLUMNS)
        frames = (metrics.get("vision") or {}).get("frames")
        if isinstance(frames, int) and len(d) and int(np.max(d[:, c.index("frame")])) >= frames:
            raise DataFormatError(p, None, f"frame {int(np.max(d[:, c.index('frame')]))} beyond the run's "
                                           f"{frames} frames")
        if isinstance(frames, int) and frames > 1 and len(d):
            rate = (sc.vision.frame_rate_hz if sc.vision is not None and sc.vision.frame_rate_hz
                    else sc.camera.frame_rate_hz)
            # the last frames may have no tracks (water): allow a few seconds before the end
            _covers(p, float(np.max(d[:, 0])), min(D, (frames - 1) / rate), 10.0 / rate)
        tables["features"] = (c, d)
    return RecordedRun(run, sc, metrics, rec, tables, overrides, changed)


def _terrain_code_changed(run: Path, record: dict, sc, accept: bool) -> bool:
    """Whether the run flew other terrain or render code than this oins's, where the replay
    rebuilds the onboard map from it (camera or radar-altimeter rows); refused unless ``accept``."""
    from oins.render.cache import code_digest

    uses_map = (sc.filter.camera and sc.camera is not None) or (sc.filter.radar_altimeter
                                                                and sc.radar_altimeter is not None)
    recorded = record.get("terrain_code")
    if not uses_map or recorded == code_digest():
        return False
    what = ("was flown by an oins that did not record its terrain code" if recorded is None
            else f"was flown with other terrain or render code (digest {str(recorded)[:12]}, this oins "
                 f"{code_digest()[:12]})")
    if not accept:
        raise InputError(f"{run / 'replay.json'}: the run {what}: the onboard map a replay rebuilds would not be "
                         f"the ground its frames showed; fly it again, or pass --accept-terrain-change "
                         f"(or --set filter.camera=false --set filter.radar_altimeter=false, which need no map)")
    log.warning("%s: the run %s; replaying it anyway (--accept-terrain-change)", run, what)
    return True


def _products(rr: RecordedRun) -> dict[str, Any]:
    """The sensor products the filter stage reads, rebuilt from the logs (no simulation)."""
    from oins.fusion.strapdown import NavState
    from oins.sensors.baro import BaroData
    from oins.sensors.gnss.stage import measurements_from_log
    from oins.sensors.imu import ImuData
    from oins.sensors.radar_altimeter import RadarAltimeterData

    out: dict[str, Any] = {}
    c, d = rr.tables["imu"]
    col = lambda n: d[:, c.index(n)]  # noqa: E731
    t_end, dt = col("t_s"), col("dt_s")
    try:
        out["imu"] = ImuData(np.concatenate([[t_end[0] - dt[0]], t_end]),
                             np.column_stack([col(f"dtheta_{a}_rad") for a in "xyz"]),
                             np.column_stack([col(f"dv_{a}_mps") for a in "xyz"]))
    except (InputError, ValueError, IndexError) as exc:
        raise DataFormatError(rr.path / "imu.parquet", None, f"not a usable IMU log: {exc}") from None
    c, d = rr.tables["gnss"]
    out["gnss"] = measurements_from_log(c, d, rr.scenario, rr.duration_s, str(rr.path / "gnss.parquet"))
    if "baro" in rr.tables:
        c, d = rr.tables["baro"]
        col = lambda n: d[:, c.index(n)]  # noqa: E731
        out["baro"] = BaroData(col("t_s"), col("pressure_pa") if "pressure_pa" in c else np.full(len(d), np.nan),
                               col("h_baro_m"), np.full(len(d), np.nan))
    if "radalt" in rr.tables:
        c, d = rr.tables["radalt"]
        col = lambda n: d[:, c.index(n)]  # noqa: E731
        out["radar_altimeter"] = RadarAltimeterData(col("t_s"), col("range_m"), np.full(len(d), np.nan),
                                                    col("valid") > 0)
    st = rr.record["initial_state"]
    out["nav0"] = NavState(float(st["lat_rad"]), float(st["lon_rad"]), float(st["h_m"]),
                           np.array(st["v_n_mps"], float), np.array(st["q_nb_wxyz"], float))
    return out


def scoring_truth(rr: RecordedRun):
    """The run's truth (scenario-step samples), regenerated from the route: for scoring only."""
    from oins.scenarios.trajectory import generate

    sc = rr.scenario
    m = sc.imu.oversample
    duration = rr.record.get("duration_s")
    fine = generate(sc.route.spec(), duration_s=duration, oversample=m)
    truth = fine if m == 1 else fine.slice(None, None, m)
    if float(truth.t_s[-1]) != rr.duration_s:
        raise DataFormatError(rr.path / "metrics.json", None, f"key 'duration_s': the route regenerated ends at "
                                                              f"{truth.t_s[-1]:g} s, the run at {rr.duration_s:g} s")
    return truth


def scoring_imu_errors(sc, ctx):
    """The IMU's simulated constant errors (:class:`oins.sensors.imu.ImuErrors`), drawn again
    from the run's seed as the inertial stage drew them (the first draws of its ``"imu"``
    stream): for scoring only (the misalignment states' ``metrics["filter"]["imu_misalignment"]``)."""
    return sc.imu.errors(ctx.rng("imu"))


def _camera_aiding(sc, truth, height_map, features):
    """The run's :class:`CameraAiding` on the recorded tracks (None without a camera)."""
    from oins.render.camera import PinholeCamera
    from oins.fusion.camera_model import NominalCamera
    from oins.scenarios.navigation import CameraAiding
    from oins.vision.config import VisionConfig
    from oins.vision.frontend import frame_times

    cfg = sc.filter.with_noise_scaled()
    if sc.camera is None or not cfg.camera:
        return None
    nominal = NominalCamera.from_camera(PinholeCamera.from_config(sc.camera))
    vcfg = sc.vision or VisionConfig()
    times = frame_times(truth, vcfg.frame_rate_hz or sc.camera.frame_rate_hz, vcfg.max_frames)
    fe = RecordedFrontEnd(*features)
    return CameraAiding(times, nominal, height_map, cfg, fe.observe, max_missed=vcfg.max_missed, steer=False)


def _height_map(sc):
    """The onboard map, over the terrain the run's renderer (or radar altimeter) used."""
    from oins.render.renderer import nadir_gsd_m
    from oins.render.camera import PinholeCamera
    from oins.terrain.onboard_map import OnboardHeightMap
    from oins.terrain.tiles import TerrainModel

    gsd = nadir_gsd_m(PinholeCamera.from_config(sc.camera), sc) if sc.camera is not None else None
    return OnboardHeightMap.for_terrain(TerrainModel.from_scenario(sc, camera_gsd_m=gsd), sc.height_map)


def _rerun_renderer(rr: RecordedRun, frame_cache):
    """The run's renderer in cache-only mode, over the cache that holds its frames."""
    from oins.render.cache import FrameCache, resolve_cache_dir
    from oins.render.renderer import ScenarioRenderer
    recorded = ((rr.metrics.get("timing") or {}).get("frame_cache") or {}).get("dir")
    root = resolve_cache_dir(frame_cache if frame_cache is not None
                             else (recorded if isinstance(recorded, str) and recorded else None))
    if root is None or not root.is_dir():
        raise InputError(f"--frame-cache {root}: no frame cache there; --frontend rerun reads the run's frames "
                         f"from the cache that its flight filled")
    renderer = ScenarioRenderer(rr.scenario, seed=int(rr.metrics.get("seed", rr.scenario.seed)),
                                frame_cache=FrameCache(root))
    renderer.cache_only = True
    return renderer


def replay(run_dir: str | Path, overrides: Sequence[str] = (), out_dir: str | Path | None = None,
           progress: Callable[[str], Callable[[float], None]] | None = None, frontend: str = "recorded",
           frame_cache: str | Path | None = None, accept_terrain_change: bool = False) -> dict[str, Any]:
    """Replay the estimator of a finished run on its logs; returns the new metrics (also written).

    ``overrides``: ``filter.KEY=VALUE`` texts (and ``vision.KEY=VALUE`` with ``frontend="rerun"``);
    ``out_dir``: default ``RUN_DIR/replay``; ``frontend``: ``"recorded"`` (the run's tracks) or
    ``"rerun"`` (the front end again on the frames of ``frame_cache``, module docstring). The
    returned metrics are the run's, with ``filter``, ``outputs``, ``timing`` and ``mapping``
    (and with the front end rerun ``vision``) replaced by the replay's (no ``mapping`` when the
    replay has no camera rows) and ``replay`` added (``run``, ``overrides``, ``frontend``).
    """
    from threadpoolctl import threadpool_limits

    from oins.fusion.filter_stage import run_scenario_filter, write_outputs
    from oins.fusion.radalt_model import RadarAltimeterAiding
    from oins.scenarios.manifest import RunManifest, guarded_run, remove_previous_outputs
    from oins.scenarios.mapping import TRUTH_COLUMNS, truth_from_features
    from oins.scenarios.navigation import camera_aiding, finish_camera, streamed_features
    from oins.scenarios.outputs import stage_outputs
    from oins.scenarios.runner import RunContext, _no_progress

    t0 = time.perf_counter()
    rr = open_run(run_dir, overrides, frontend, accept_terrain_change)
    out = Path(out_dir) if out_dir is not None else rr.path / REPLAY_DIR
    if out.resolve() == rr.path.resolve():
        raise InputError(f"--out {out}: the run folder itself (its files would be overwritten); give another folder")
    io.check_output(out, "--out", "folder", need_bytes=10_000_000)
    progress = progress or _no_progress
    products = _products(rr)
    nav0 = products.pop("nav0")
    sc = rr.scenario
    truth = scoring_truth(rr)
    seed = int(rr.metrics.get("seed", sc.seed))
    ctx = RunContext(scenario=sc, seed=seed, out_dir=out, duration_s=rr.record.get("duration_s"),
                     truth_rate_hz=float(rr.record.get("truth_rate_hz") or 10.0), progress=progress, truth=truth)
    ctx.products.update(products)
    if sc.imu is not None:
        ctx.products["imu_errors"] = scoring_imu_errors(sc, ctx)
    cfg = sc.filter
    want_cam = sc.camera is not None and cfg.camera
    want_radalt = cfg.radar_altimeter and "radar_altimeter" in products
    rerun = want_cam and frontend == "rerun"
    if rerun:
        ctx.products["renderer"] = _rerun_renderer(rr, frame_cache)
    hm = _height_map(sc) if (want_cam or want_radalt) else None
    aiding = []
    scorer = landmark_truth = None
    if rerun:  # checks that every frame is cached (before anything is written), starts reading them
        cam, scorer, landmark_truth = camera_aiding(ctx, hm)
    else:
        cam = _camera_aiding(sc, truth, hm, rr.tables["features"]) if want_cam else None
        feats = rr.tables.get("features")
        if cam is not None and feats is not None and set(TRUTH_COLUMNS) <= set(feats[0]):
            # the replayed filter's landmarks, scored against the truth columns the run logged
            def landmark_truth(lmap):
                return truth_from_features(lmap, [feats])
    if cam is not None:
        aiding.append(cam)
    if want_radalt:
        aiding.append(RadarAltimeterAiding(products["radar_altimeter"], hm, cfg.with_noise_scaled()))
    t_read = time.perf_counter() - t0
    created = [d for d in [out, *out.parents] if not d.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        remove_previous_outputs(out)
        manifest = RunManifest(out, sc.name, seed)
        with guarded_run(manifest, created):
            with io.recording(manifest.add), threadpool_limits(limits=1, user_api="blas"):
                manifest.write()
                ts = time.perf_counter()
                with streamed_features(scorer):
                    res, err, nz, stride = run_scenario_filter(sc, truth, products, ctx.rng, progress("filter"),
                                                               aiding=aiding, nav0=nav0)
                t_filter = time.perf_counter() - ts
                ctx.products["filter"] = res
                write_outputs(ctx, res, err, nz, stride)
                if rerun or landmark_truth is not None:
                    finish_camera(ctx, cam, scorer, landmark_truth)
                elif cam is not None:
                    ctx.metrics["filter"]["camera"] = cam.summary()
                stage_outputs(ctx)
                metrics = copy.deepcopy(rr.metrics)
                for key in ("filter", "outputs", "mapping", "integrity") + (("vision",) if rerun else ()):
                    if key in ctx.metrics:
                        metrics[key] = ctx.metrics[key]
                if cam is None:  # no camera rows in the replay: no landmarks of its own
                    metrics.pop("mapping", None)
                if rr.overrides:
                    metrics["overrides"] = list(rr.metrics.get("overrides", [])) + rr.overrides
                wall = time.perf_counter() - t0
                metrics["timing"] = {"wall_s": wall, "read_s": t_read, "filter_s": t_filter,
                                     "realtime_factor": rr.duration_s / wall if wall > 0 else float("inf"),
                                     "original_wall_s": pick_wall(rr.metrics)}
                metrics["timing"].update({k: v for k, v in ctx.metrics.get("timing", {}).items()
                                          if k in ("camera_rows_ms_per_frame", "camera_rows_cpu_ms_per_frame",
                                                   "vision_ms_per_frame")})
                if cam is not None and "camera_rows_ms_per_frame" not in metrics["timing"]:
                    metrics["timing"].update(cam.timing())
                metrics["replay"] = {"run": str(rr.path), "overrides": rr.overrides,
                                     "frontend": "rerun" if rerun else "recorded"}
                if rr.terrain_code_changed:
                    metrics["replay"]["terrain_code_changed"] = True
                metrics["files"] = sorted(set(manifest.names()) | {"metrics.json", "manifest.json"})
                io.write_json(out / "metrics.json", metrics)
    finally:
        for a in aiding:
            getattr(a, "close", lambda: None)()
    return metrics


def pick_wall(metrics: dict) -> float | None:
    from oins.scenarios.runfiles import pick

    return pick(metrics, "timing.wall_s")


#: The front end's main figures, compared after a replay that reran it.
VISION_FIGURES = ("vision_mean_tracks", "vision_match_precision", "vision_median_track_err_px")


def compare(old: dict, new: dict, vision: bool = False) -> list[tuple[str, str, float | None, float | None]]:
    """``(label, unit, old, new)`` of the filter's (``vision``: the front end's) main figures of
    two metrics dicts."""
    from oins.scenarios.runfiles import MAIN_FIGURES, pick

    keys = VISION_FIGURES if vision else FILTER_FIGURES
    out = []
    for f in MAIN_FIGURES:
        if f.key in keys:
            a, b = pick(old, *f.paths), pick(new, *f.paths)
            if a is not None or b is not None:
                out.append((f.label, f.unit, a, b))
    return out


def comparison_table(old: dict, new: dict, vision: bool = False) -> str:
    """Aligned text: label, old, new, delta (new - old) of :func:`compare`."""
    from oins.scenarios.runfiles import format_figure

    rows = compare(old, new, vision)
    if not rows:
        return "  (no front-end figures)" if vision else "  (no filter figures)"
    w = max(len(r[0]) for r in rows)
    fmt = lambda v, u: "-" if v is None else format_figure(v, u)  # noqa: E731
    lines = [f"  {'figure':<{w}s}  {'run':>12s}  {'replay':>12s}  {'delta':>12s}"]
    for label, unit, a, b in rows:
        d = None if a is None or b is None else b - a
        ds = "-" if d is None else ("0" if d == 0 else f"{d:+.4g}")
        lines.append(f"  {label:<{w}s}  {fmt(a, unit):>12s}  {fmt(b, unit):>12s}  {ds:>12s}")
    return "\n".join(lines)


__all__ = ["replay", "open_run", "FRONTENDS", "RecordedRun", "RecordedFrontEnd", "scoring_truth", "compare", "comparison_table",
           "REPLAY_DIR"]
