"""Rendered datasets in the EuRoC / ASL layout, with exact ground truth (``oins dataset``).

Layout (``DIR/``)::

    mav0/cam0/data/<t_ns>.png                 colour frames (8-bit RGB PNG)
    mav0/cam0/data.csv                        #timestamp [ns],filename
    mav0/cam0/sensor.yaml                     intrinsics, distortion, resolution, rate, T_BS
    mav0/cam0/depth/<t_ns>.tiff               z_c depth along the optical axis, float32 m (0 = no terrain)
    mav0/cam0/poses.csv                       per frame: camera ECEF position and C_ec quaternion,
                                              body geodetic position and Euler angles
    mav0/imu0/data.csv                        ideal IMU (body axes), EuRoC columns
    mav0/imu0/sensor.yaml                     T_BS = identity (the IMU frame is the body frame), rate,
                                              noise densities of the scenario's IMU grade (datasheet)
    mav0/state_groundtruth_estimate0/data.csv body pose in the local ENU frame R at the first position
    mav0/state_groundtruth_estimate0/sensor.yaml  T_BS = identity
    mav0/correspondences/<t1_ns>_<t2_ns>.csv  for chosen frame pairs: a pixel grid of frame 1 ray cast
                                              into the mesh and projected into frame 2, with visibility
    dataset.json                              what is inside (written last: its presence = complete)

The ``sensor.yaml`` files are plain YAML (no ``%YAML:1.0`` directive, no ``!!opencv-matrix``
tags): PyYAML's ``safe_load`` and OpenCV's ``FileStorage`` read them, with EuRoC's keys
(``T_BS`` as ``cols, rows, data``; integer ``rate_hz``; ``intrinsics`` fu, fv, cu, cv;
``distortion_model: radial-tangential`` with EuRoC's four coefficients k1, k2, p1, p2).
A lens with a nonzero k3, a non-integer frame rate or IMU rate is refused before any work.

Timestamps are nanoseconds of UTC (the scenario's ``start_time_utc`` + t). Frames: body
``b`` = (x right wing, y nose, z up) is EuRoC's sensor frame ``S`` of imu0 and of the
ground truth; ``T_BS`` of cam0 maps camera (OpenCV) coordinates to body coordinates
(``C_bc`` and the lever arm). Ground-truth frame ``R``: ENU at the first body position.

Resumable: every file is written atomically; frames (PNG + depth) and pair files already
present are kept, so an interrupted run continues where it stopped and the result is
byte-identical to an uninterrupted one (rendering is deterministic). Stale temporary files
of a killed run are removed on restart.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import math
import logging
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from oins import earth, io
from oins.errors import DataFormatError, InputError
from oins.rotations import C_nb_from_euler, quat_from_dcm

log = logging.getLogger(__name__)

FORMAT = "oins-euroc-1"
CORR_COLUMNS = ("u1_px", "v1_px", "u2_px", "v2_px", "x_e_m", "y_e_m", "z_e_m", "visible")
POSE_COLUMNS = ("timestamp_ns", "t_s", "cam_x_e_m", "cam_y_e_m", "cam_z_e_m", "q_ec_w", "q_ec_x", "q_ec_y", "q_ec_z",
                "lat_deg", "lon_deg", "h_m", "roll_deg", "pitch_deg", "heading_deg")


def timestamps_ns(start_utc: dt.datetime, t_s: np.ndarray) -> np.ndarray:
    """Integer ns of UTC for scenario times ``t_s`` (s): ``start + t`` rounded to 1 ns."""
    base = int(start_utc.replace(microsecond=0).timestamp()) * 1_000_000_000 + start_utc.microsecond * 1000
    return base + np.rint(np.asarray(t_s, float) * 1e9).astype(np.int64)


def _write_bytes(path: Path, data: bytes) -> None:
    with io.atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _yaml_list(values) -> str:
    return "[" + ", ".join(f"{float(x):.17g}" for x in np.asarray(values, float).ravel()) + "]"


def _yaml_T_BS(T) -> str:
    # EuRoC's layout of a 4x4 matrix: a plain map (no ``!!opencv-matrix`` tag, so that
    # PyYAML's safe_load reads it too); OpenCV's FileStorage reads ``data`` as a sequence.
    return f"T_BS:\n  cols: 4\n  rows: 4\n  data: {_yaml_list(T)}\n"


def integer_rate_hz(rate_hz: float, key: str) -> int:
    """``rate_hz`` as the integer EuRoC's ``sensor.yaml`` states; raises unless it is one."""
    n = int(round(rate_hz))
    if n < 1 or abs(rate_hz - n) > 1e-9 * max(1.0, rate_hz):
        raise InputError(f"{key}: EuRoC's sensor.yaml states an integer rate_hz, got {rate_hz!r} Hz "
                         "(choose an integer rate for a dataset)")
    return n


def check_radtan(dist_coeffs, key: str = "camera.dist_coeffs") -> None:
    """Refuse a lens EuRoC's ``radial-tangential`` model (k1, k2, p1, p2) cannot state: a nonzero k3."""
    d = np.asarray(dist_coeffs, float).ravel()
    if d.size > 4 and d[4] != 0.0:
        raise InputError(f"{key}: k3 = {d[4]!r} (with its calibration error): EuRoC's radial-tangential "
                         "model has four coefficients (k1, k2, p1, p2); a dataset needs k3 = 0")


def _cam_yaml(camera, rate_hz: int) -> str:
    T = np.eye(4)
    T[:3, :3] = camera.C_bc
    T[:3, 3] = camera.lever_arm_b_m
    K = camera.K
    d = camera.dist_coeffs
    return (
        "# oins rendered camera (EuRoC / ASL sensor.yaml; plain YAML 1.1, no directive, no tags).\n"
        "# OpenCV pinhole, pixel centres at integer coordinates; frames rendered through the lens below.\n"
        "# T_BS: camera (OpenCV x right, y down, z optical axis) -> body (x right wing, y nose, z up).\n"
        "sensor_type: camera\n"
        "comment: oins down-looking camera (rendered)\n"
        + _yaml_T_BS(T)
        + f"rate_hz: {int(rate_hz)}\n"
        f"resolution: [{camera.width_px}, {camera.height_px}]\n"
        "camera_model: pinhole\n"
        f"intrinsics: {_yaml_list([K[0, 0], K[1, 1], K[0, 2], K[1, 2]])}  # fu, fv, cu, cv [px]\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: {_yaml_list(d[:4])}  # k1, k2, p1, p2 (OpenCV; k3 = 0)\n"
    )


def imu_noise_densities(grade) -> dict[str, float]:
    """EuRoC's four IMU noise figures of an IMU grade's datasheet (one sigma, largest axis).

    ``grade`` is a :class:`oins.sensors.imu.ImuGrade` or a preset name. Noise densities are
    the angle / velocity random walks (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)); the random walks are
    those of the first-order Gauss-Markov bias instability ``sigma`` with correlation time
    ``tau`` over times short against ``tau``: ``sigma sqrt(2 / tau)`` (rad/s^2/sqrt(Hz),
    m/s^3/sqrt(Hz)).
    """
    from oins.sensors import imu

    g = imu.GRADES[grade] if isinstance(grade, str) else grade
    return {
        "gyroscope_noise_density": float(np.max(g.gyro_arw_rad_sqrts)),
        "gyroscope_random_walk": float(np.max(g.gyro_gm_sigma_radps * np.sqrt(2.0 / g.gyro_gm_tau_s))),
        "accelerometer_noise_density": float(np.max(g.accel_vrw_mps_sqrts)),
        "accelerometer_random_walk": float(np.max(g.accel_gm_sigma_mps2 * np.sqrt(2.0 / g.accel_gm_tau_s))),
    }


def _imu_yaml(rate_hz: int, grade_name: str) -> str:
    n = imu_noise_densities(grade_name)
    return (
        "# oins IMU; the IMU frame is the body frame (x right wing, y nose, z up).\n"
        "# data.csv holds the IDEAL rates of the truth trajectory (no errors); the noise figures\n"
        f"# below are the datasheet values of the scenario's IMU grade ({grade_name!r}), for an estimator.\n"
        "sensor_type: imu\n"
        f"comment: oins ideal IMU rates; noise figures of the {grade_name} grade datasheet\n"
        + _yaml_T_BS(np.eye(4))
        + f"rate_hz: {int(rate_hz)}\n"
        f"gyroscope_noise_density: {n['gyroscope_noise_density']:.17g}  # [rad / s / sqrt(Hz)]\n"
        f"gyroscope_random_walk: {n['gyroscope_random_walk']:.17g}  # [rad / s^2 / sqrt(Hz)]\n"
        f"accelerometer_noise_density: {n['accelerometer_noise_density']:.17g}  # [m / s^2 / sqrt(Hz)]\n"
        f"accelerometer_random_walk: {n['accelerometer_random_walk']:.17g}  # [m / s^3 / sqrt(Hz)]\n"
    )


def _truth_yaml() -> str:
    return (
        "# oins ground truth: the body pose (x right wing, y nose, z up) in ENU at the first body position.\n"
        "sensor_type: visual-inertial\n"
        "comment: oins truth trajectory (exact, from the route generator); S = the body frame = imu0\n"
        + _yaml_T_BS(np.eye(4))
    )


def _clean_stale(root: Path) -> None:
    for p in root.rglob(".*.tmp"):
        try:
            p.unlink()
        except OSError:
            pass


#: Written first: the settings of the generation, so that a rerun resumes only its own files.
PARAMS_FILE = ".oins-dataset-params.json"


def _claim_folder(root: Path, params: dict) -> None:
    """Refuse a folder that holds frames of other settings (a resume would mix old frames
    with new poses); record the settings otherwise."""
    path = root / PARAMS_FILE
    text = json.dumps(params, indent=1, sort_keys=True) + "\n"
    if path.is_file():
        if path.read_text(encoding="utf-8") == text:
            return
        raise InputError(f"{root}: holds a dataset made with other settings (scenario, seed, duration, pairs "
                         "or frames); give another folder or empty this one")
    if (root / "mav0").exists() or (root / "dataset.json").exists():
        raise InputError(f"{root}: holds a dataset of unknown settings; give another folder or empty this one")
    io.write_text_atomic(path, text)


def parse_pairs(text: str) -> tuple[int, ...]:
    """``"1,2"`` -> (1, 2): frame gaps of the correspondence pairs."""
    try:
        gaps = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--pairs: expected comma-separated positive integers, got {text!r}") from None
    if not gaps or min(gaps) < 1:
        raise InputError(f"--pairs: expected comma-separated positive integers, got {text!r}")
    return gaps


def generate_dataset(scenario, out_dir, duration_s: float | None = None, seed: int | None = None,
                     pair_gaps: tuple[int, ...] = (1, 2), grid_step_px: int = 16, max_frames: int = 0,
                     progress: Callable[[float], None] | None = None, renderer=None,
                     stop_after: int | None = None, split: str = "sequence") -> dict:
    """Render ``scenario`` into a dataset in ``out_dir`` (see the module docstring).

    Parameters
    ----------
    duration_s : fly only this long (default: the whole route)
    pair_gaps : correspondences between frames k and k + gap for each gap (``split="sequence"``)
    grid_step_px : pixel grid spacing of the correspondences
    max_frames : at most this many frames (0 = all); with a split: reference frames
    stop_after : testing aid: return after rendering this many new frames (as if interrupted)
    split : ``"sequence"`` (frames along the route, pairs ``pair_gaps`` apart), ``"viewpoint"`` or
        ``"illumination"`` (each route frame a reference, paired with its variants, see
        :mod:`oins.vision.splits`)

    Returns
    -------
    the ``dataset.json`` content (or ``{"complete": False}`` when stopped early).
    """
    from oins.render.renderer import ScenarioRenderer
    from oins.scenarios.trajectory import generate
    from oins.terrain.raycast import TerrainRaycaster
    from oins.vision import splits
    from oins.vision.frontend import frame_times

    from oins.scenarios.preflight import check_scenario

    root = Path(out_dir)
    mav = root / "mav0"
    splits.check_split(split)
    check_scenario(scenario, "dataset", duration_s)  # every input and the output before any work
    from oins.render.camera import PinholeCamera
    from oins.render.config import CameraConfig

    cam_cfg = renderer.camera_config if renderer is not None else (getattr(scenario, "camera", None) or CameraConfig())
    true_cam = renderer.camera if renderer is not None else PinholeCamera.true_from_config(cam_cfg)
    check_radtan(true_cam.dist_coeffs)
    cam_rate_hz = integer_rate_hz(cam_cfg.frame_rate_hz, "camera.frame_rate_hz")
    imu_rate_hz = integer_rate_hz(1.0 / scenario.route.time_step_s, "route.time_step_s (IMU rate 1 / time_step_s)")
    imu_grade = getattr(getattr(scenario, "imu", None), "grade", None) or "tactical"
    io.check_output(root, "--out", "folder")
    root.mkdir(parents=True, exist_ok=True)
    _clean_stale(root)
    spec = scenario.route.spec()
    truth = generate(spec, duration_s=duration_s)
    params = {
        "scenario": scenario.model_dump(mode="json"), "seed": scenario.seed if seed is None else seed,
        "duration_s": float(truth.t_s[-1]), "pair_gaps": list(pair_gaps), "grid_step_px": grid_step_px,
        "max_frames": max_frames}
    if split != "sequence":  # (a sequence dataset keeps the settings file of earlier versions)
        params["split"] = split
    _claim_folder(root, params)
    own = renderer is None
    if own:
        renderer = ScenarioRenderer(scenario, seed=seed)
    renderers = {"": renderer}
    try:
        camera = renderer.camera
        rate = renderer.camera_config.frame_rate_hz
        times = frame_times(truth, rate, max_frames)
        start = scenario.route.start_time_utc
        ell = truth.ellipsoid
        rc = TerrainRaycaster(renderer.terrain)
        from oins.render.pose import body_pose, camera_pose_from_body, world_to_pixel

        # -- the views: (t_ns, t_s, body pose, renderer key), and the pairs (a, b, variant name)
        views = []
        pairs = []
        for k, t in enumerate(times):
            r, C_eb = body_pose(truth, float(t))
            views.append((int(timestamps_ns(start, [t])[0]), float(t), splits.BodyPose(r, C_eb), ""))
        n_ref = len(views)
        if split == "sequence":
            pairs = [(k, k + g, f"gap {g}") for k in range(n_ref) for g in pair_gaps if k + g < n_ref]
        elif split == "viewpoint":
            centre = np.array([[0.5 * (camera.width_px - 1), 0.5 * (camera.height_px - 1)]])
            for k in range(n_ref):
                t_ns_ref, t, body, _ = views[k]
                pos, C_ec = camera_pose_from_body(body.r_e_m, body.C_eb, camera)
                X, hit = rc.cast(pos, C_ec, centre, camera)
                if not hit[0]:
                    raise InputError(f"viewpoint split: no terrain at the image centre of the frame at t = {t:.3f} s")
                for j, (name, kind, value) in enumerate(splits.VIEWPOINT_VARIANTS, start=1):
                    v = splits.viewpoint_pose(body, X[0], camera, ell, kind, value)
                    views.append((t_ns_ref + j, t, v, ""))  # same instant, +j ns: unique names
                    pairs.append((k, len(views) - 1, name))
        else:  # illumination
            lon0 = math.degrees(float(truth.lon_rad[0]))
            for j, (name, kind, value) in enumerate(splits.ILLUMINATION_VARIANTS):
                start_v = splits.illumination_start(start, lon0, kind, value)
                if start_v == start:
                    continue
                key = f"illumination {j}"
                sc_v = scenario.model_copy(update={"route": scenario.route.model_copy(
                    update={"start_time_utc": start_v})})
                renderers[key] = ScenarioRenderer(sc_v, seed=seed, camera=renderer.camera,
                                                  nominal_camera=renderer.nominal_camera, terrain=renderer.terrain)
                for k in range(n_ref):
                    _, t, body, _ = views[k]
                    views.append((int(timestamps_ns(start_v, [t])[0]), t, body, key))
                    pairs.append((k, len(views) - 1, name))
        t_ns = np.array([v[0] for v in views], np.int64)
        if len(np.unique(t_ns)) != len(t_ns):
            raise InputError(f"split {split!r}: two views share a timestamp (a variant equals a reference)")
        poses = [camera_pose_from_body(v[2].r_e_m, v[2].C_eb, camera) for v in views]
        n = len(views)
        total = n + len(pairs)
        done = 0
        new = 0
        for k, (ts_ns, t, _, key) in enumerate(views):
            pos, C_ec = poses[k]
            png = mav / "cam0" / "data" / f"{ts_ns}.png"
            tif = mav / "cam0" / "depth" / f"{ts_ns}.tiff"
            if not (png.exists() and tif.exists()):
                if stop_after is not None and new >= stop_after:
                    return {"complete": False, "frames_written": new}
                fr = renderers[key].render(pos, C_ec, t_s=float(t))
                ok1, dbuf = cv2.imencode(".tiff", np.ascontiguousarray(fr.depth_m, np.float32))
                ok2, ibuf = cv2.imencode(".png", np.ascontiguousarray(fr.rgb[:, :, ::-1]))
                if not (ok1 and ok2):
                    raise InputError(f"cannot encode frame {k} at t = {t:.3f} s")
                _write_bytes(tif, dbuf.tobytes())
                _write_bytes(png, ibuf.tobytes())
                new += 1
            done += 1
            if progress:
                progress(done / total)
        # correspondences from the mesh, with visibility
        W, H = camera.width_px, camera.height_px
        g = np.arange(grid_step_px / 2.0 - 0.5, W - 0.5, grid_step_px)
        h = np.arange(grid_step_px / 2.0 - 0.5, H - 0.5, grid_step_px)
        uu, vv = np.meshgrid(g, h)
        grid = np.column_stack([uu.ravel(), vv.ravel()])
        pair_files = []
        for a, b, _ in pairs:
            name = f"{t_ns[a]}_{t_ns[b]}.csv"
            pair_files.append(name)
            path = mav / "correspondences" / name
            if not path.exists():
                pa, Ca = poses[a]
                pb, Cb = poses[b]
                X, hit = rc.cast(pa, Ca, grid, camera)
                uv2, _ = world_to_pixel(np.where(hit[:, None], X, 0.0), pb, Cb, camera)
                vis = np.zeros(len(grid), bool)
                if hit.any():
                    vis[hit] = rc.visible(X[hit], pb, Cb, camera)
                rows = np.column_stack([grid, np.where(hit[:, None], uv2, np.nan), X, vis.astype(float)])
                io.write_csv(path, CORR_COLUMNS, rows, fmt=["%.4f"] * 4 + ["%.4f"] * 3 + ["%d"])
            done += 1
            if progress:
                progress(done / total)
        # tables (cheap, rewritten every time, deterministic), in timestamp order
        order = np.argsort(t_ns, kind="stable")
        io.write_text_atomic(mav / "cam0" / "data.csv",
                             "#timestamp [ns],filename\n" + "".join(f"{t_ns[k]},{t_ns[k]}.png\n" for k in order))
        io.write_text_atomic(mav / "cam0" / "sensor.yaml", _cam_yaml(camera, cam_rate_hz))
        rows = []
        for k in order:
            ts_ns, t, body, _ = views[k]
            pos, C_ec = poses[k]
            lat, lon, hh, roll, pitch, heading = body.geodetic_and_euler(ell)
            rows.append([ts_ns, t, *pos, *quat_from_dcm(C_ec), np.degrees(lat), np.degrees(lon), hh,
                         np.degrees(roll), np.degrees(pitch), np.degrees(heading) % 360.0])
        io.write_csv(mav / "cam0" / "poses.csv", POSE_COLUMNS, np.array(rows, dtype=object),
                     fmt=["%d"] + ["%.9f"] + ["%.4f"] * 3 + ["%.12f"] * 4 + ["%.10f"] * 2 + ["%.4f"] + ["%.6f"] * 3)
        _write_imu_and_truth(mav, truth, start, imu_rate_hz, imu_grade)
        info = {
            "format": FORMAT,
            "scenario": scenario.name,
            "seed": renderer.seed,
            "split": split,
            "frames": n,
            "frame_rate_hz": rate,
            "width_px": camera.width_px,
            "height_px": camera.height_px,
            "K": camera.K.tolist(),
            "dist_coeffs": camera.dist_coeffs.tolist(),
            "start_time_utc": start.isoformat(),
            "pairs": [{"frame1": f"{t_ns[a]}.png", "frame2": f"{t_ns[b]}.png", "correspondences": name,
                       "split": split, "variant": variant}
                      for (a, b, variant), name in zip(pairs, pair_files)],
            "grid_step_px": grid_step_px,
            "world_frame": "ECEF (poses.csv, correspondences); ground truth: ENU at the first body position",
        }
        if split == "illumination":
            info["variants_start_time_utc"] = {
                name: splits.illumination_start(start, math.degrees(float(truth.lon_rad[0])), kind, value).isoformat()
                for name, kind, value in splits.ILLUMINATION_VARIANTS}
        io.write_json(root / "dataset.json", info)
        if progress:
            progress(1.0)
        return info
    finally:
        for key, r in renderers.items():
            if key or own:
                r.close()


def _write_imu_and_truth(mav: Path, truth, start, rate_hz: int, grade_name: str) -> None:
    ell = truth.ellipsoid
    ts = timestamps_ns(start, truth.t_s)
    imu = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1]," \
          "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
    w = truth.omega_ib_b_radps
    f = truth.f_ib_b_mps2
    imu += "".join(f"{t},{a:.12g},{b:.12g},{c:.12g},{d:.12g},{e:.12g},{g:.12g}\n"
                   for t, (a, b, c), (d, e, g) in zip(ts.tolist(), w.tolist(), f.tolist()))
    io.write_text_atomic(mav / "imu0" / "data.csv", imu)
    io.write_text_atomic(mav / "imu0" / "sensor.yaml", _imu_yaml(rate_hz, grade_name))
    r = np.array(earth.geodetic_to_ecef(truth.lat_rad, truth.lon_rad, truth.h_m, ell)).T.reshape(-1, 3)
    C_en0 = earth.C_en(truth.lat_rad[0], truth.lon_rad[0])
    p_R = (r - r[0]) @ C_en0  # rows: C_ne0 (r - r0)
    C_en = np.stack([earth.C_en(a, b) for a, b in zip(truth.lat_rad, truth.lon_rad)])
    C_Rb = C_en0.T @ C_en @ C_nb_from_euler(truth.roll_rad, truth.pitch_rad, truth.heading_rad)
    q = quat_from_dcm(C_Rb)
    v_R = np.einsum("ij,njk,nk->ni", C_en0.T, C_en, truth.v_n_mps)
    head = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
            "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
            "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
            "b_a_RS_S_z [m s^-2]\n")
    body = "".join(
        f"{t},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},{qq[0]:.12f},{qq[1]:.12f},{qq[2]:.12f},{qq[3]:.12f},"
        f"{v[0]:.9f},{v[1]:.9f},{v[2]:.9f},0,0,0,0,0,0\n"
        for t, p, qq, v in zip(ts.tolist(), p_R.tolist(), q.tolist(), v_R.tolist()))
    io.write_text_atomic(mav / "state_groundtruth_estimate0" / "data.csv", head + body)
    io.write_text_atomic(mav / "state_groundtruth_estimate0" / "sensor.yaml", _truth_yaml())


# -- reading -----------------------------------------------------------------------------------


@contextlib.contextmanager
def _quiet_opencv():
    """OpenCV's own error lines (libtiff, libpng) off: a bad file is reported once, by us."""
    try:
        import cv2.utils.logging as cvlog
    except ImportError:  # an OpenCV without the logging module
        yield
        return
    level = cvlog.getLogLevel()
    cvlog.setLogLevel(cvlog.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        cvlog.setLogLevel(level)



class Dataset:
    """A dataset written by :func:`generate_dataset` (read side, for ``oins detectors``)."""

    def __init__(self, root, check: bool = True):
        self.root = Path(root)
        meta = self.root / "dataset.json"
        if not meta.is_file():
            raise DataFormatError(meta, None, "no dataset.json: not an oins dataset, or its generation did not finish")
        try:
            self.info = json.loads(meta.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise DataFormatError(meta, exc.lineno, f"malformed JSON: {exc.msg}") from None
        except UnicodeDecodeError as exc:
            raise DataFormatError(meta, None, f"not UTF-8 text (byte {exc.start}): not a dataset.json") from None
        if not isinstance(self.info, dict):
            raise DataFormatError(meta, None, f"expected a JSON object, got {type(self.info).__name__}")
        if self.info.get("format") != FORMAT:
            raise DataFormatError(meta, None, f"format {self.info.get('format')!r}, expected {FORMAT!r}")
        try:
            self.K = np.array(self.info["K"], float).reshape(3, 3)
            self.dist_coeffs = np.array(self.info.get("dist_coeffs", [0.0] * 5), float).ravel()
            if self.dist_coeffs.size not in (4, 5) or not np.isfinite(self.dist_coeffs).all():
                raise ValueError
            self.size_wh = (int(self.info["width_px"]), int(self.info["height_px"]))
            if min(self.size_wh) < 1:
                raise ValueError
            pairs = self.info["pairs"]
            if not all(isinstance(q, dict) and {"frame1", "frame2", "correspondences"} <= set(q)
                       and all(isinstance(q[k], str) for k in ("frame1", "frame2", "correspondences"))
                       for q in pairs):
                raise ValueError
            if not np.isfinite(self.K).all():
                raise ValueError
        except (KeyError, TypeError, ValueError):
            raise DataFormatError(meta, None, "expected keys 'K' (3x3, finite), 'dist_coeffs' (4 or 5, finite), "
                                  "'width_px', 'height_px' and 'pairs' (frame1, frame2, correspondences), as written "
                                  "by oins dataset") from None
        from oins.render.camera import PinholeCamera

        #: the camera of the frames (K and lens distortion of dataset.json)
        self.camera = PinholeCamera(*self.size_wh, self.K, dist_coeffs=self.dist_coeffs)
        from oins.rotations import dcm_from_quat

        path = self.root / "mav0" / "cam0" / "poses.csv"
        self._poses = {}
        if not path.is_file():
            raise DataFormatError(path, None, "missing (the camera poses of the frames)")
        with open(path, encoding="utf-8", errors="replace") as fh:
            header = fh.readline().strip().split(",")
            if tuple(header) != POSE_COLUMNS:
                raise DataFormatError(path, 1, f"columns {header}, expected {list(POSE_COLUMNS)}")
            for line_no, line in enumerate(fh, start=2):
                if not line.strip():
                    continue
                f = line.strip().split(",")
                if len(f) != len(POSE_COLUMNS):
                    raise DataFormatError(path, line_no, f"expected {len(POSE_COLUMNS)} values, found {len(f)} "
                                          "(truncated file?)")
                try:
                    vals = np.array(f[1:], float)
                except ValueError:
                    raise DataFormatError(path, line_no, "non-numeric value") from None
                if not np.isfinite(vals).all() or abs(np.linalg.norm(vals[4:8]) - 1.0) > 1e-6:
                    raise DataFormatError(path, line_no, "expected finite values and a unit quaternion")
                # the ns timestamp stays text: it has more digits than a float keeps
                self._poses[f"{f[0]}.png"] = (vals[1:4], dcm_from_quat(vals[4:8]))
        for q in pairs:
            for k in ("frame1", "frame2"):
                if q[k] not in self._poses:
                    raise DataFormatError(path, None, f"no pose of frame {q[k]} (named by a pair in dataset.json; "
                                          "truncated file?)")
        if check:
            self.check_files()

    def check_files(self) -> None:
        """Open every frame, depth map and correspondence file the pairs name (before any
        evaluation): a missing, truncated or foreign file raises :class:`DataFormatError`."""
        size = (self.info.get("height_px"), self.info.get("width_px"))
        frames = sorted({q[k] for q in self.pairs for k in ("frame1", "frame2")})
        for name in frames:
            for depth, img in ((False, self.image(name)), (True, self.depth(name))):
                if None not in size and img.shape[:2] != size:
                    raise DataFormatError(self._frame_path(name, depth), None,
                                          f"{img.shape[1]}x{img.shape[0]}, dataset.json says {size[1]}x{size[0]}")
        for q in self.pairs:
            rows = self.correspondences(q)
            if rows.ndim != 2 or rows.shape[1] != len(CORR_COLUMNS):
                raise DataFormatError(self.root / "mav0" / "correspondences" / q["correspondences"], None,
                                      f"expected {len(CORR_COLUMNS)} columns")

    def _frame_path(self, name: str, depth: bool) -> Path:
        cam = self.root / "mav0" / "cam0"
        return cam / "depth" / (name[:-4] + ".tiff") if depth else cam / "data" / name

    @property
    def pairs(self) -> list[dict]:
        return list(self.info["pairs"])

    def image(self, name: str, gray: bool = True) -> np.ndarray:
        path = self._frame_path(name, depth=False)
        if not path.is_file():  # (cv2.imread would print a warning of its own)
            raise DataFormatError(path, None, "missing image")
        with _quiet_opencv():
            img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
        if img is None:
            raise DataFormatError(path, None, "cannot read image")
        return img if gray else img[:, :, ::-1]

    def depth(self, name: str) -> np.ndarray:
        path = self._frame_path(name, depth=True)
        if not path.is_file():
            raise DataFormatError(path, None, "missing depth map")
        with _quiet_opencv():
            d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise DataFormatError(path, None, "cannot read depth map (truncated or not a TIFF)")
        if d.ndim != 2 or d.dtype != np.float32:
            raise DataFormatError(path, None, f"expected a one-band float32 depth map, got {d.dtype} {d.shape}")
        return d

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Camera ECEF position (3,) m and C_ec (3, 3) of a frame."""
        return self._poses[name]

    def correspondences(self, pair: dict) -> np.ndarray:
        """(N, 8) rows of :data:`CORR_COLUMNS` of a pair."""
        return io.read_csv(self.root / "mav0" / "correspondences" / pair["correspondences"])[1]

    def warp(self, pair: dict):
        """A :class:`oins.vision.evaluation.DepthWarp` between the two frames of ``pair``."""
        from oins.vision.evaluation import DepthWarp

        a, b = pair["frame1"], pair["frame2"]
        return DepthWarp(self.depth(a), self.pose(a), self.depth(b), self.pose(b), self.camera)
