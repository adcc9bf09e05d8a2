"""The map of reference points (landmarks.csv / landmarks.geojson, metrics.mapping) and the
fading-vision events (oins.fusion.vision_fade), on the demo in the exact-pixel test mode
(no rendering: seconds a run)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from oins import earth
from oins.fusion.filter_config import FilterConfig
from oins.fusion.integrity_events import IntegrityLog
from oins.fusion.landmark_map import LANDMARK_COLUMNS, horizontal_ellipse
from oins.fusion.vision_fade import VisionFadeDetector
from oins.scenarios.runner import STAGES, RunContext
from oins.scenarios.schema import load_scenario
from oins.terrain.onboard_map import HeightMapConfig

#: a forced lake around the demo's first leg from about 90 to 120 s, 3 km beyond it on every side
LAKE = "{kind='water', lat_min_deg=44.991, lat_max_deg=45.051, lon_min_deg=44.9859, lon_max_deg=45.0701}"


def _exact(overrides=(), noise_px=0.5, **filter_keys):
    sc = load_scenario("demo", list(overrides))
    # the exact front end's points are nodes of the onboard map: the map's only error is its
    # departure from the tangent plane a landmark starts on, which the start models; 1 cm stands for 0
    keys = dict(camera_measurements="exact", exact_pixel_noise_px=noise_px, pixel_sigma_px=0.5, map_sigma_m=0.01,
                map_bias_sigma_m=0.0,
                radar_altimeter=False, camera_calibration=False)
    keys.update(filter_keys)
    return sc.model_copy(update={"filter": FilterConfig(**keys), "height_map": HeightMapConfig(error_sigma_m=0.0),
                                 "camera": sc.camera.model_copy(update={"preview_frames": 0})})


def _run(sc, out, duration_s, seed=7):
    out.mkdir(parents=True, exist_ok=True)
    ctx = RunContext(scenario=sc, seed=seed, out_dir=out, duration_s=duration_s)
    for name, stage in STAGES:
        if name not in ("vision", "render", "radar_altimeter"):
            stage(ctx)
    return ctx


def _read(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_landmarks_files_agree_with_the_filter(tmp_path):
    """Every landmark started is one row of landmarks.csv and one GeoJSON point; positions,
    covariances and ellipses agree with each other; the observations add up to the filter's
    camera rows; the landmarks still in use carry their joint covariance."""
    ctx = _run(_exact(), tmp_path, 60.0)
    cam = ctx.metrics["filter"]["camera"]
    d = _read(tmp_path / "landmarks.csv")
    assert tuple(d.dtype.names) == LANDMARK_COLUMNS
    assert len(d) == cam["landmarks_started"] == ctx.metrics["mapping"]["count"] > 24
    # each observation used is two camera rows (rows rejected by the gate are not counted)
    used = ctx.metrics["filter"]["rows"]["cam"]["used"]
    assert 2 * d["n_obs"].sum() <= used <= 2 * d["n_obs"].sum() + ctx.metrics["filter"]["rows"]["cam"]["rejected"]
    assert np.all(d["t_first_s"] <= d["t_last_s"]) and np.all(d["t_last_s"] <= 60.0)
    # geodetic and ECEF columns are the same point; the covariance is the ECEF one rotated to ENU
    lm = ctx.products["landmarks"]
    lat, lon, h = earth.ecef_to_geodetic(d["x_e_m"], d["y_e_m"], d["z_e_m"], earth.WGS84)
    np.testing.assert_allclose(np.degrees(lat), d["lat_deg"], atol=1e-9)
    np.testing.assert_allclose(np.degrees(lon), d["lon_deg"], atol=1e-9)
    np.testing.assert_allclose(h, d["h_m"], atol=1e-3)
    P = lm.covariances_enu_m2()
    np.testing.assert_allclose(d["cov_uu_m2"], P[:, 2, 2], rtol=1e-5)
    np.testing.assert_allclose(d["sigma_up_m"], np.sqrt(P[:, 2, 2]), rtol=1e-3, atol=5e-5)  # written to 0.1 mm
    for k in range(len(d)):
        a, b, az = horizontal_ellipse(P[k, :2, :2])
        np.testing.assert_allclose([d["sigma_major_m"][k], d["sigma_minor_m"][k]], [a, b], atol=1e-4)
        # the major axis direction really carries the largest variance
        u = np.array([math.sin(math.radians(az)), math.cos(math.radians(az))])
        assert u @ P[k, :2, :2] @ u == pytest.approx(a * a, rel=1e-6)
    # trace of the covariance is invariant under the rotation
    np.testing.assert_allclose(np.trace(P, axis1=1, axis2=2), np.trace(lm.covariances_e_m2(), axis1=1, axis2=2))
    # joint covariance of the landmarks active at the end: its diagonal blocks are their records
    ids = lm.final_ids
    assert len(ids) == np.sum(d["end"] == 2) > 0
    for j, i in enumerate(ids):
        np.testing.assert_array_equal(lm.final_P_e_m2[3 * j:3 * j + 3, 3 * j:3 * j + 3], lm.records[i].P_e_m2)
    # GeoJSON: RFC 7946 points, one per row, at the same place
    gj = json.loads((tmp_path / "landmarks.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == len(d)
    for f, la, lo in zip(gj["features"], d["lat_deg"], d["lon_deg"]):
        assert f["geometry"]["type"] == "Point"
        assert f["geometry"]["coordinates"][0] == pytest.approx(lo, abs=1e-8)
        assert f["geometry"]["coordinates"][1] == pytest.approx(la, abs=1e-8)
        assert {"sigma_major_m", "sigma_minor_m", "major_azimuth_deg", "sigma_up_m", "n_obs"} <= set(f["properties"])
    # scored against the truth (exact mode: the map nodes): every landmark has one, errors of metres
    m = ctx.metrics["mapping"]
    assert m["scored"] == m["count"] and m["horizontal_error_95_m"] < 15.0 and m["vertical_error_95_m"] < 10.0


def test_landmarks_in_use_at_the_end_are_consistent_over_seeds(tmp_path):
    """Joint NEES of the landmarks in use at the end (their joint covariance, cross terms included),
    summed over 3 seeds, inside its chi-square 0.05-99.95 % bounds.

    It failed (sum 486 for chi2(216)) until the landmark's start counted the map's departure
    from its tangent plane (``map_linearization_var_m2``): on the demo's steep relief a start
    could be 3 m off its plane with 0.3 m of sigma across it, and no later pixel corrects that
    (10 seeds, 90 s, each chi2(72): 56-76 since, sum 654 for 720)."""
    total, dof = 0.0, 0
    for seed in range(3):
        ctx = _run(_exact(), tmp_path / str(seed), 90.0, seed=seed)
        j = ctx.metrics["mapping"]["nees_final_joint"]
        total += j["value"]
        dof += j["dof"]
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], dof)
    assert lo < total < hi, (total, dof)


def test_fade_detector_hysteresis():
    log = IntegrityLog()
    det = VisionFadeDetector(min_tracks=10, frames=3, integrity=log)
    tracks = [50, 40, 5, 50, 4, 3, 2, 1, 0, 20, 3, 30, 30, 30, 30]
    for k, n in enumerate(tracks):
        det.step(0.5 * k, n, 2 * n)
    assert [(e.event, e.t_s, e.statistic, e.threshold) for e in log.events] == [
        ("vision_fade", 3.0, 2.0, 10.0), ("vision_recovered", 6.5, 30.0, 10.0)]
    (iv,) = det.summary()["intervals"]
    assert iv["min_tracks"] == 0 and iv["duration_s"] == pytest.approx(3.5)


def test_fade_over_forced_water_is_reported_and_survived(tmp_path):
    """A forced lake under the demo's first leg (exact mode: no tracks over it): vision_fade is
    reported when the tracks go, vision_recovered when they come back, new landmarks start after
    it; through the fade the horizontal error stays inside the filter's own ellipse at every epoch
    (2-dof NEES below chi2(2)'s 1 - 1e-4 quantile: failure probability < 1e-2 over the fade's
    epochs for a consistent filter) and the share of epochs inside 3 sigma per axis is high."""
    ctx = _run(_exact([f"terrain.cover=[{LAKE}]"]), tmp_path, 180.0)
    # the camera's events as the run wrote them into integrity.csv (beside the GNSS monitor's)
    import csv
    from types import SimpleNamespace

    with open(tmp_path / "integrity.csv", newline="") as fh:
        events = [SimpleNamespace(**{**r, "t_s": float(r["t_s"]), "statistic": float(r["statistic"]),
                                     "threshold": float(r["threshold"])})
                  for r in csv.DictReader(fh) if r["source"] == "camera"]
    assert [e.event for e in events] == ["vision_fade", "vision_recovered"]
    fade, back = events
    assert fade.source == "camera" and fade.statistic < fade.threshold == 12.0 <= back.statistic
    assert 30.0 < fade.t_s < 100.0 and back.t_s - fade.t_s > 30.0 and back.t_s < 175.0
    fades = ctx.metrics["filter"]["camera"]["fades"]
    assert fades["count"] == 1 and fades["intervals"][0]["t_start_s"] == fade.t_s
    nav = _read(tmp_path / "nav.csv")
    during = (nav["t_s"] >= fade.t_s) & (nav["t_s"] <= back.t_s)
    assert during.sum() > 30
    q = (nav["err_e_m"] / nav["sigma_e_m"]) ** 2 + (nav["err_n_m"] / nav["sigma_n_m"]) ** 2
    assert q[during].max() < stats.chi2.ppf(1 - 1e-4, 2), q[during].max()
    inside = (np.abs(nav["err_e_m"]) < 3 * nav["sigma_e_m"]) & (np.abs(nav["err_n_m"]) < 3 * nav["sigma_n_m"])
    assert inside[during].mean() > 0.95
    # tracks and landmarks resume after the fade
    d = _read(tmp_path / "landmarks.csv")
    assert np.sum(d["t_first_s"] > back.t_s) >= 4
    after = nav["t_s"] > back.t_s + 5.0
    assert np.all(nav["n_cam"][after] > 0)


def test_refinement_with_the_final_calibration_is_the_joint_update():
    """LandmarkMap.refine_with_calibration equals the Kalman update of the joint (landmark,
    calibration) state by whatever the later data said of the calibration alone (Gaussian
    conditioning on a constant), boresight as rotation matrices in the filter's convention
    (C_bc_hat = C_bc_true Rot(dtheta), feedback R <- R Rot(-dtheta_hat))."""
    from scipy.spatial.transform import Rotation

    from oins.fusion.landmark_map import CalibrationLink, LandmarkMap

    rng = np.random.default_rng(4)
    A = np.diag([3.0, 3.0, 5.0, 2.0, 2.0, 2.0, 1e-3, 1e-3, 1e-3]) @ rng.standard_normal((9, 9))
    P = A @ A.T + np.diag(np.r_[1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 1e-7, 1e-7, 1e-7])  # (landmark, calibration) at the drop
    X1, intr1 = np.array([3.2e6, 3.2e6, 4.5e6]), np.array([1.5, -2.0, 0.7])
    R1 = Rotation.from_rotvec([1e-3, -2e-3, 5e-4]).as_matrix()
    # later data: a direct measurement of the calibration errors (any linear Gaussian one would do)
    Rm = np.diag(np.r_[0.5, 0.5, 0.5, 1e-8, 1e-8, 1e-8])
    H = np.hstack([np.zeros((6, 3)), np.eye(6)])
    z = rng.multivariate_normal(np.zeros(6), H @ P @ H.T + Rm)  # innovation: estimated minus measured errors
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + Rm)
    dx = K @ z  # the joint update's error estimate (estimated minus true)
    P_post = P - K @ H @ P
    X_joint = X1 - dx[:3]
    intr2 = intr1 - dx[3:6]
    R2 = R1 @ Rotation.from_rotvec(-dx[6:]).as_matrix()
    lm = LandmarkMap(earth.WGS84)
    lm.add(1, 0, 0.0, 1.0, 5, 0, X1, P[:3, :3], calib=CalibrationLink.from_filter(P[:3, 3:], P[3:, 3:], intr1, R1))
    assert lm.refine_with_calibration(intr2, R2, P_post[3:, 3:]) == 1
    r = lm.records[0]
    np.testing.assert_allclose(r.X_e_m, X_joint, rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.P_e_m2, P_post[:3, :3], rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(lm.as_recorded().records[0].X_e_m, X1)
    assert lm.refine_with_calibration(intr2, R2, P_post[3:, 3:]) == 0  # once only


def test_truth_of_a_landmark_is_the_mean_hit_over_its_window_in_any_chunking():
    """truth_from_features: the mean of the track's hits from t_first_s to t_last_s (no-hit rows
    and rows outside the window ignored, two landmarks on one track each their own window), the
    same however the rows are cut into blocks; the birth-frame truth is the first frame's hit."""
    from oins.fusion.landmark_map import LandmarkMap
    from oins.scenarios.mapping import TRUTH_COLUMNS, truth_from_features

    rng = np.random.default_rng(3)
    lmap = LandmarkMap(earth.WGS84)
    X, P = np.zeros(3), np.eye(3)
    # track 5: two landmarks (1.0-2.0 s, then 3.0-3.5 s); track 9: one (0.5-2.5 s); track 11: never hit
    for tid, a, b in [(5, 1.0, 2.0), (9, 0.5, 2.5), (5, 3.0, 3.5), (11, 0.5, 1.0), (42, 1.0, 1.5)]:
        lmap.add(tid, 0, a, b, 3, 0, X, P)
    rows = []
    for t in np.arange(0.0, 4.01, 0.5):
        for tid in (5, 9, 11, 13):
            hit = 0.0 if tid == 11 or (tid == 9 and t == 1.5) else 1.0
            rows.append([t, tid, hit, *(rng.normal(size=3) * 10 + 1e6)])
    f = np.array(rows)
    names = TRUTH_COLUMNS

    def expect(tid, a, b):
        w = (f[:, 1] == tid) & (f[:, 0] >= a) & (f[:, 0] <= b) & (f[:, 2] > 0)
        return f[w, 3:].mean(axis=0), f[w & (f[:, 0] == a), 3:]

    mean, birth = truth_from_features(lmap, [(names, f)])
    for k, (tid, a, b) in enumerate([(5, 1.0, 2.0), (9, 0.5, 2.5), (5, 3.0, 3.5)]):
        m, b0 = expect(tid, a, b)
        np.testing.assert_allclose(mean[k], m, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(birth[k], b0[0])
    assert np.isnan(mean[3:]).all() and np.isnan(birth[3:]).all()  # no hits / no rows
    cols = [names.index(c) for c in reversed(names)]  # another column order, rows in blocks of 5, shuffled
    g = f[rng.permutation(len(f))][:, cols]
    blocks = [(tuple(reversed(names)), g[i:i + 5]) for i in range(0, len(g), 5)]
    mean2, birth2 = truth_from_features(lmap, blocks)
    np.testing.assert_allclose(mean2, mean, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.isnan(birth2), np.isnan(birth))
    np.testing.assert_array_equal(birth2[:3], birth[:3])


def test_map_linearization_term_is_the_unscented_second_moment_of_the_departure():
    """map_linearization_var_m2 on surfaces with known answers: a plane 0, a quadratic
    ``k x^2 / 2`` along E ``3 k^2 s^4 / 4`` (the Gaussian fourth moment), a kink through the
    point ``D^2 s^2 / 2``; a rotated covariance sees the curvature along its major axis only."""
    from oins.fusion.camera_model import map_linearization_var_m2

    ell = earth.WGS84
    lat0, lon0 = math.radians(45.0), math.radians(45.0)
    m_m, n_m = earth.radii_of_curvature(lat0, ell)
    X = np.array(earth.geodetic_to_ecef(lat0, lon0, 0.0, ell), float).reshape(3)

    def local(lat, lon):  # E, N of the point, m (the map's surface at h = 0)
        return (np.asarray(lon) - lon0) * n_m * math.cos(lat0), (np.asarray(lat) - lat0) * m_m

    s, k, D = 4.0, 0.02, 0.3
    P = np.diag([s**2, 1.0])
    plane = lambda lat, lon: 0.3 * local(lat, lon)[0] - 0.7 * local(lat, lon)[1] + 100.0  # noqa: E731
    assert map_linearization_var_m2(plane, X, (0.3, -0.7), P, ell) == pytest.approx(0.0, abs=1e-10)
    quad = lambda lat, lon: 0.5 * k * local(lat, lon)[0] ** 2 + 0.1 * local(lat, lon)[0]  # noqa: E731
    assert map_linearization_var_m2(quad, X, (0.1, 0.0), P, ell) == pytest.approx(0.75 * k**2 * s**4, rel=1e-4)
    kink = lambda lat, lon: D * np.maximum(local(lat, lon)[0], 0.0)  # noqa: E731
    assert map_linearization_var_m2(kink, X, (0.0, 0.0), P, ell) == pytest.approx(0.5 * D**2 * s**2, rel=1e-4)
    # the same quadratic seen by a covariance whose major axis points north: only its 1 m along E
    assert map_linearization_var_m2(quad, X, (0.1, 0.0), np.diag([1.0, s**2]), ell) == pytest.approx(
        0.75 * k**2, rel=1e-4)
