"""The front end on rendered frames (default terrain, 4000 m, 110 km/h, 640x480 at 2 Hz).

Done-when of issue 6: >= 150 tracked points per frame on textured land, >= 95 % of the
accepted matches within 1 px of the true correspondence, median track error <= 0.3 px;
over water few or no tracks and <= 5 % of the matches wrong. Few frames keep it fast.
"""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

from oins.io import read_table
from oins.scenarios.runner import fly
from oins.scenarios.schema import parse_scenario
from oins.scenarios.trajectory import generate
from oins.vision.frontend import FEATURE_COLUMNS, run_scenario_frontend

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _demo(**sections) -> dict:
    data = tomllib.loads(resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text())
    for k in ("imu", "gnss", "faults", "camera", "terrain", "vision"):
        data.pop(k, None)
    data.update(sections)
    return data


def _run(lake_fraction: float, frames: int = 6):
    sc = parse_scenario(_demo(terrain={"lake_fraction": lake_fraction}, camera={"preview_frames": 0},
                              vision={"max_frames": frames}))
    truth = generate(sc.route.spec(), duration_s=frames / 2.0)
    return run_scenario_frontend(sc, truth)


@pytest.fixture(scope="module")
def land():
    return _run(0.0)


def test_land_done_when(land):
    m = land.metrics
    assert m["frames"] == 6
    assert m["mean_tracks"] >= 150 and m["min_tracks"] >= 150
    assert m["match_precision"] >= 0.95
    assert m["median_track_err_px"] <= 0.3
    assert m["truth"] == "raycast"


def test_measurements_table(land):
    t = land.table
    assert t.shape[1] == len(FEATURE_COLUMNS)
    col = {c: t[:, i] for i, c in enumerate(FEATURE_COLUMNS)}
    # times are the frame times; every (frame, track) pair once; pixels inside the image
    assert set(np.unique(col["t_s"])) == {0.0, 0.5, 1.0, 1.5, 2.0, 2.5}
    pairs = col["frame"] * 1e6 + col["track_id"]
    assert len(np.unique(pairs)) == len(pairs)
    assert col["u_px"].min() >= 0 and col["u_px"].max() <= 639 and col["v_px"].max() <= 479
    assert np.all(col["sigma_px"] == 0.3)
    # truth points are on the ground, about 3.5-4 km below the camera (ECEF radius ~6.37e6 m)
    r = np.linalg.norm(t[:, 7:10], axis=1)
    assert np.all(col["true_hit"] == 1) and np.all((r > 6.36e6) & (r < 6.38e6))
    # errors exist exactly for re-observed points
    assert np.all(np.isfinite(col["match_err_px"]) == (col["n_obs"] >= 2))


def test_water_gives_few_tracks_and_few_wrong_matches():
    m = _run(1.0, frames=4).metrics
    assert m["mean_tracks"] <= 10
    assert m["wrong_matches"] <= 0.05 * max(m["matches"], 1)


def test_fly_writes_features_and_metrics(tmp_path):
    sc = parse_scenario(_demo(camera={"preview_frames": 0, "width_px": 320, "height_px": 240},
                              vision={"max_frames": 3}))
    metrics = fly(sc, tmp_path, duration_s=2.0)
    v = metrics["vision"]
    assert v["frames"] == 3 and {"frames", "mean_tracks", "match_precision"} <= set(v)
    cols, data = read_table(tmp_path / "features.parquet")
    assert tuple(cols) == FEATURE_COLUMNS and len(data) > 0
    # same scenario + seed: the same bytes
    fly(sc, tmp_path / "again", duration_s=2.0)
    assert (tmp_path / "again" / "features.parquet").read_bytes() == (tmp_path / "features.parquet").read_bytes()
    # without a [camera] section the stage does nothing
    metrics = fly(parse_scenario(_demo()), tmp_path / "nocam", duration_s=1.0)
    assert "vision" not in metrics and not (tmp_path / "nocam" / "features.parquet").exists()


def _poses(scenario_dict, times):
    from oins.render.camera import PinholeCamera
    from oins.render.pose import camera_pose

    sc = parse_scenario(scenario_dict)
    truth = generate(sc.route.spec(), duration_s=max(times) + 0.5)
    cam = PinholeCamera.from_config(sc.camera)
    return cam, {t: camera_pose(truth, float(t), cam) for t in times}


def test_rendered_tracks_triangulate_within_predicted_error(land):
    """Tracked points of two frames 1 s apart, triangulated with the true poses, against the ray-cast truth."""
    from oins.vision.geometry import triangulate

    t = land.table
    col = {c: t[:, i] for i, c in enumerate(FEATURE_COLUMNS)}
    a, b = 0.0, 1.0
    cam, poses = _poses(_demo(terrain={"lake_fraction": 0.0}, camera={"preview_frames": 0}), [a, b])
    ia = col["t_s"] == a
    ib = col["t_s"] == b
    ids = np.intersect1d(col["track_id"][ia], col["track_id"][ib])
    assert len(ids) > 150
    ra = {int(i): k for k, i in zip(np.nonzero(ia)[0], col["track_id"][ia])}
    rb = {int(i): k for k, i in zip(np.nonzero(ib)[0], col["track_id"][ib])}
    rows_a = np.array([ra[int(i)] for i in ids])
    rows_b = np.array([rb[int(i)] for i in ids])
    uv = np.stack([t[rows_a, 3:5], t[rows_b, 3:5]], axis=1)
    sigma = 0.3  # the front end's reported pixel noise
    tri = triangulate(uv, np.stack([poses[a][0], poses[b][0]]), np.stack([poses[a][1], poses[b][1]]), cam.K,
                      sigma_px=sigma)
    truth_pts = t[rows_a, 7:10]
    err = tri.points_w - truth_pts
    nees = np.einsum("pi,pij,pj->p", err, np.linalg.inv(tri.cov_w), err)
    # errors within the prediction: 3 dof, 99 % bound 11.3 -- for all but a few percent of points
    assert np.mean(nees < 11.34) > 0.95
    # and the prediction is not vacuous: hundreds of metres along the line of sight, metres across
    assert 50 < np.median(np.sqrt(tri.cov_w[:, 2, 2])) < 1000


def test_rendered_resection_within_predicted_covariance(land):
    """Pose of the last frame from >= 6 tracked points whose ground truth is known (ray cast at birth)."""
    from oins.vision.geometry import resect

    t = land.table
    col = {c: t[:, i] for i, c in enumerate(FEATURE_COLUMNS)}
    tl = col["t_s"].max()
    cam, poses = _poses(_demo(terrain={"lake_fraction": 0.0}, camera={"preview_frames": 0}), [tl])
    p_true, C_true = poses[tl]
    last = np.nonzero(col["t_s"] == tl)[0]
    first_seen = {}
    for k in range(len(t)):
        first_seen.setdefault(int(col["track_id"][k]), k)
    rng = np.random.default_rng(0)
    nees = []
    for _ in range(30):
        pick = rng.choice(last, 8, replace=False)
        X = np.stack([t[first_seen[int(col["track_id"][k])], 7:10] for k in pick])
        res = resect(X, t[pick, 3:5], cam.K, sigma_px=0.3, ransac=True, reprojection_px=2.0)
        d = C_true @ res.C_wc.T - np.eye(3)
        e = np.concatenate([[d[2, 1], d[0, 2], d[1, 0]], p_true - res.cam_pos_w])
        nees.append(e @ np.linalg.solve(res.cov, e))
    nees = np.array(nees)
    # 6 dof: 99 % bound 16.8; pixel errors of the tracker are a bit heavier-tailed than Gaussian
    assert np.mean(nees < 16.81) >= 0.9


def test_depth_map_truth_agrees_with_ray_casting():
    from oins.testing import render_segment
    from oins.vision.frontend import TruthCaster

    seg = render_segment("demo", duration_s=3.0)  # cached: shared with other tests of this worker
    fr = seg.frames[2]
    rng = np.random.default_rng(1)
    uv = rng.uniform([5, 5], [634, 474], (300, 2))
    p_rc, hit_rc = seg.caster.cast(fr, uv)
    assert seg.caster.source == "raycast"
    p_d, hit_d = TruthCaster(None, seg.camera).cast(fr, uv)
    both = hit_rc & hit_d
    assert both.mean() > 0.9
    err = np.linalg.norm(p_rc[both] - p_d[both], axis=1)
    assert np.median(err) < 0.5  # metres, at ~3.7 km range


def test_prediction_uses_the_navigation_solution():
    """Windows predicted from a navigation solution: a 50 m error still tracks, a 2 km one finds nothing."""
    from types import SimpleNamespace

    sc = parse_scenario(_demo(terrain={"lake_fraction": 0.0}, camera={"preview_frames": 0, "width_px": 320,
                                                                        "height_px": 240},
                              vision={"max_frames": 3, "window_px": 20.0}))
    truth = generate(sc.route.spec(), duration_s=1.5)
    out = {}
    for north_m in (0.0, 50.0, 2000.0):
        # the offset grows with time, as an INS error does (0 at the first frame)
        dlat = north_m / 6.37e6 * truth.t_s / truth.t_s[-1]
        nav = SimpleNamespace(t_s=truth.t_s, lat_rad=truth.lat_rad + dlat, lon_rad=truth.lon_rad, h_m=truth.h_m,
                              C_nb=truth.C_nb)
        out[north_m] = run_scenario_frontend(sc, truth, nav=nav).metrics
    assert out[0.0]["prediction"] == "navigation solution"
    assert out[0.0]["mean_tracks"] > 50
    assert out[50.0]["mean_tracks"] > 0.9 * out[0.0]["mean_tracks"]
    assert out[2000.0]["mean_tracks"] < 0.05 * out[0.0]["mean_tracks"]


def test_scored_against_truth_when_the_prediction_uses_a_wrong_navigation_pose():
    """A navigation pose 300 m off (as a free INS gives) steers the prediction only: the scores
    are computed with the true camera pose and must still meet the Done-when."""
    from oins.render.renderer import ScenarioRenderer
    from oins.vision.config import VisionConfig
    from oins.vision.frontend import TrackerFrontEnd, TruthCaster, frame_times, run_frontend

    sc = parse_scenario(_demo(terrain={"lake_fraction": 0.0}, camera={"preview_frames": 0}))
    truth = generate(sc.route.spec(), duration_s=2.5)
    cfg = VisionConfig()
    renderer = ScenarioRenderer(sc)
    try:
        frames = [renderer.render_time(truth, float(t)) for t in frame_times(truth, 2.0, 6)]
        poses = {float(f.t_s): (f.cam_pos_e_m + np.array([300.0, -200.0, 100.0]), f.C_ec) for f in frames}
        res = run_frontend(frames, TrackerFrontEnd(cfg.tracker()), renderer.camera,
                           TruthCaster(renderer, renderer.camera), nav_pose=lambda t: poses[t])
    finally:
        renderer.close()
    m = res.metrics
    assert m["prediction"] == "navigation solution"
    assert m["mean_tracks"] >= 150
    assert m["match_precision"] >= 0.95
    assert m["median_track_err_px"] <= 0.3
