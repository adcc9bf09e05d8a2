"""``oins replay``: the estimator rerun on a recorded run's logs (oins.scenarios.replay)."""

import json
import shutil

import numpy as np
import pytest

from oins import io
from oins.cli import main
from oins.scenarios.replay import replay
from oins.scenarios.runfiles import main_figures


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, demo_scenario):
    """20 s of the whole demo (camera, front end, radar altimeter, filter): (run folder, metrics)."""
    from oins.scenarios.runner import fly

    out = tmp_path_factory.mktemp("recorded") / "run"
    cache = tmp_path_factory.mktemp("recorded-frames")  # its frames, for --frontend rerun
    return out, fly(demo_scenario, out, duration_s=20.0, report=False, frame_cache=cache)


def _copy(run, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(run, dst, ignore=shutil.ignore_patterns("replay", "frames"))
    return dst


def test_unchanged_replay_reproduces_the_run_exactly(recorded, tmp_path):
    run, m = recorded
    before = (run / "metrics.json").read_bytes()
    r = replay(run, out_dir=tmp_path / "rep")
    assert m["filter"]["camera"]["landmarks_started"] > 0  # the camera rows took part
    assert r["filter"] == m["filter"]  # every figure, bit for bit (JSON floats round-trip exactly)
    assert [(f.key, v) for f, v in main_figures(r)] == [(f.key, v) for f, v in main_figures(m)]
    # the estimate itself, not only its figures
    assert (tmp_path / "rep" / "nav.csv").read_bytes() == (run / "nav.csv").read_bytes()
    assert (tmp_path / "rep" / "estimate.tum").read_bytes() == (run / "estimate.tum").read_bytes()
    # the replayed filter's landmarks, rescored against the run's logged truth: the same map
    assert r["mapping"] == m["mapping"] and m["mapping"]["count"] > 0
    assert (tmp_path / "rep" / "landmarks.csv").read_bytes() == (run / "landmarks.csv").read_bytes()
    assert (run / "metrics.json").read_bytes() == before  # the run's own files are left alone
    assert r["replay"] == {"run": str(run), "overrides": [], "frontend": "recorded"}


@pytest.mark.parametrize("setting", ["filter.camera=false", "filter.pixel_sigma_px=1.5"])
def test_replay_with_another_filter_setting_changes_the_figures(recorded, tmp_path, setting, capsys):
    run, m = recorded
    out = tmp_path / "rep"
    assert main(["replay", str(run), "--set", setting, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    r = json.loads((out / "metrics.json").read_text())
    assert r["replay"]["overrides"] == [setting]
    old = {f.key: v for f, v in main_figures(m)}
    new = {f.key: v for f, v in main_figures(r)}
    assert new["filter_horizontal_rms_m"] != old["filter_horizontal_rms_m"]
    assert new["filter_nees_mean"] != old["filter_nees_mean"]
    assert r["vision"] == m["vision"]  # the recorded tracks: the front end's figures are carried over
    if setting == "filter.camera=false":
        assert "camera" not in r["filter"] and r["filter"]["rows"]["cam"]["used"] == 0
        assert "mapping" not in r and not (out / "landmarks.csv").exists()  # no landmarks of its own
    else:
        assert r["filter"]["rows"]["cam"]["used"] > 0
        # the landmarks are the replayed filter's (another pixel sigma: other estimates)
        assert r["mapping"]["count"] > 0 and r["mapping"] != m["mapping"]
        assert (out / "landmarks.csv").read_bytes() != (run / "landmarks.csv").read_bytes()
    # the printed table: old, new and their difference
    line = next(s for s in text.splitlines() if "horizontal error, RMS" in s)
    assert f"{new['filter_horizontal_rms_m'] - old['filter_horizontal_rms_m']:+.4g}" in line


def test_replay_scores_its_own_integrity(recorded, tmp_path):
    """metrics.json ``integrity`` is the replayed filter's (it was the run's, carried over): with
    another pixel sigma the protection levels (from the filter's covariance) change, and with the
    monitor off there are none."""
    run, m = recorded
    out = tmp_path / "rep"
    assert main(["replay", str(run), "--set", "filter.pixel_sigma_px=1.5", "--out", str(out)]) == 0
    r = json.loads((out / "metrics.json").read_text())
    assert r["integrity"]["protection"]["epochs"] == m["integrity"]["protection"]["epochs"] > 0
    assert r["integrity"]["protection"]["hpl_median_m"] != m["integrity"]["protection"]["hpl_median_m"]
    off = tmp_path / "off"
    assert main(["replay", str(run), "--set", "filter.integrity=false", "--out", str(off)]) == 0
    assert json.loads((off / "metrics.json").read_text())["integrity"]["protection"] == {"epochs": 0}


def _refused(args, capsys, *words):
    code = main(["replay", *map(str, args)])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


def test_bad_input_is_refused_before_anything_is_written(recorded, tmp_path, capsys):
    run, _ = recorded
    _refused([tmp_path / "nowhere"], capsys, "nowhere", "no such run folder")
    (tmp_path / "empty").mkdir()
    _refused([tmp_path / "empty"], capsys, "empty", "metrics.json")
    assert not (tmp_path / "empty" / "replay").exists()
    _refused([run, "--set", "imu.grade=mems", "--out", tmp_path / "o1"], capsys, "imu.grade", "[filter]")
    _refused([run, "--set", "filter.no_such_key=1", "--out", tmp_path / "o2"], capsys, "no_such_key")
    _refused([run, "--set", "filter.pixel_sigma_px=-1", "--out", tmp_path / "o3"], capsys, "pixel_sigma_px")
    assert not any((tmp_path / f"o{i}").exists() for i in (1, 2, 3))

    bad = _copy(run, tmp_path)
    (bad / "gnss.parquet").unlink()
    _refused([bad], capsys, "gnss.parquet", "missing")
    assert not (bad / "replay").exists()

    bad = _copy(run, tmp_path / "t")
    raw = (bad / "features.parquet").read_bytes()
    (bad / "features.parquet").write_bytes(raw[: len(raw) // 2])  # cut off mid-file
    _refused([bad], capsys, "features.parquet")
    assert not (bad / "replay").exists()

    bad = _copy(run, tmp_path / "s")
    cols, data = io.read_table(bad / "imu.parquet")
    io.write_table(bad / "imu", cols, data[: len(data) // 2])  # a readable log that stops half way
    _refused([bad], capsys, "imu.parquet", "truncated")
    assert not (bad / "replay").exists()

    bad = _copy(run, tmp_path / "r")
    (bad / "replay.json").unlink()
    _refused([bad], capsys, "replay.json")


@pytest.mark.parametrize("recorded_code", ["0" * 64, None])
def test_a_run_of_other_terrain_code_is_refused_unless_accepted(recorded, tmp_path, capsys, recorded_code):
    """The replay rebuilds the onboard map with this oins's terrain code: a run whose
    ``replay.json`` records another digest (or none, an older run) is refused where the map is
    used, replayed where it is not (camera and radar altimeter off), and replayed with a
    warning and a mark under --accept-terrain-change."""
    run, m = recorded
    rec = json.loads((run / "replay.json").read_text())
    assert len(rec["terrain_code"]) == 64  # the run recorded its digest
    bad = _copy(run, tmp_path)
    if recorded_code is None:
        rec.pop("terrain_code")
    else:
        rec["terrain_code"] = recorded_code
    (bad / "replay.json").write_text(json.dumps(rec))
    _refused([bad, "--out", tmp_path / "o1"], capsys, "replay.json", "terrain")
    assert not (tmp_path / "o1").exists()
    no_map = ["--set", "filter.camera=false", "--set", "filter.radar_altimeter=false"]
    assert main(["replay", str(bad), *no_map, "--out", str(tmp_path / "o2")]) == 0
    r = json.loads((tmp_path / "o2" / "metrics.json").read_text())
    assert "terrain_code_changed" not in r["replay"]
    assert main(["replay", str(bad), "--accept-terrain-change", "--out", str(tmp_path / "o3")]) == 0
    r = json.loads((tmp_path / "o3" / "metrics.json").read_text())
    assert r["replay"]["terrain_code_changed"] is True
    assert r["filter"] == m["filter"]  # the same code here in fact: the same figures


def test_recorded_front_end_gives_the_rows_of_each_frame_in_order(recorded):
    from oins.scenarios.replay import RecordedFrontEnd

    run, _ = recorded
    cols, data = io.read_table(run / "features.parquet")
    fe = RecordedFrontEnd(cols, data)
    t = data[:, cols.index("t_s")]
    t5 = np.unique(t)[5]
    ids, uv, n_obs = fe.observe(float(t5))
    sel = t == t5
    assert np.array_equal(ids, data[sel, cols.index("track_id")].astype(np.int64))
    assert np.array_equal(uv[:, 0], data[sel, cols.index("u_px")])
    assert np.array_equal(n_obs, data[sel, cols.index("n_obs")].astype(np.int64))
    ids, uv, n_obs = fe.observe(float(t5) + 0.25)  # no frame then
    assert ids.shape == (0,) and uv.shape == (0, 2) and n_obs.shape == (0,)


def test_front_end_rerun_on_cached_frames_reproduces_the_run_exactly(recorded, tmp_path):
    """--frontend rerun: the Harris front end again, in the loop with the replayed filter, on the
    frames the run left in the frame cache (the image chain after the cache drawn again from the
    seed): the same tracks, landmarks and figures, bit for bit."""
    run, m = recorded
    r = replay(run, out_dir=tmp_path / "rep", frontend="rerun")
    assert r["replay"]["frontend"] == "rerun"
    assert r["filter"] == m["filter"] and r["vision"] == m["vision"] and r["mapping"] == m["mapping"]
    for name in ("nav.csv", "features.parquet", "landmarks.csv"):
        assert (tmp_path / "rep" / name).read_bytes() == (run / name).read_bytes(), name


def test_front_end_rerun_with_another_vision_setting_changes_the_tracks(recorded, tmp_path, capsys):
    run, m = recorded
    out = tmp_path / "k08"
    assert main(["replay", str(run), "--frontend", "rerun", "--set", "vision.harris_k=0.08", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    r = json.loads((out / "metrics.json").read_text())
    assert r["vision"]["mean_tracks"] != m["vision"]["mean_tracks"]
    assert r["filter"]["horizontal_error_m"] != m["filter"]["horizontal_error_m"]
    assert (out / "features.parquet").read_bytes() != (run / "features.parquet").read_bytes()
    assert "tracked points per frame" in text
    # the recorded tracks cannot follow a front-end setting: refused
    _refused([run, "--set", "vision.harris_k=0.08", "--out", tmp_path / "o"], capsys, "vision.harris_k", "rerun")
    assert not (tmp_path / "o").exists()


def test_front_end_rerun_refuses_missing_frames_before_writing(recorded, tmp_path, capsys):
    """Nothing is rendered in a replay: an empty cache, or one with a frame gone, is refused."""
    run, m = recorded
    empty = tmp_path / "empty-cache"
    empty.mkdir()
    _refused([run, "--frontend", "rerun", "--frame-cache", empty, "--out", tmp_path / "o1"], capsys,
             "empty-cache", "not cached")
    _refused([run, "--frontend", "rerun", "--frame-cache", tmp_path / "nowhere", "--out", tmp_path / "o2"], capsys,
             "nowhere", "no frame cache")
    cache = tmp_path / "cache"
    shutil.copytree(m["timing"]["frame_cache"]["dir"], cache)
    victim = sorted(cache.rglob("*.npz"))[7]
    victim.unlink()
    err = _refused([run, "--frontend", "rerun", "--frame-cache", cache, "--out", tmp_path / "o3"], capsys,
                   "1 of the run's", "not cached")
    assert "frames" in err
    assert not any((tmp_path / f"o{i}").exists() for i in (1, 2, 3))


def test_error_ablation_copy_replays_without_the_removed_source(recorded, tmp_path):
    """benchmarks/error_ablation.py: the copy's pseudoranges lack exactly the removed
    components (the logged truth), and the copy replays (another estimate)."""
    import importlib.util
    from pathlib import Path

    import pyarrow.parquet as pq

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "error_ablation.py"
    spec = importlib.util.spec_from_file_location("error_ablation", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    run, m = recorded
    out = tmp_path / "noiono"
    assert mod.main([str(run), "--remove", "iono,multipath", "--out", str(out)]) == 0
    old, new = pq.read_table(run / "gnss.parquet"), pq.read_table(out / "gnss.parquet")
    col = lambda t, c: t.column(c).to_numpy(zero_copy_only=False).astype(float)  # noqa: E731
    part = col(old, "truth_iono_m") - col(old, "iono_corr_m") + col(old, "truth_multipath_m")
    ok = np.isfinite(col(old, "pr_m"))
    assert ok.sum() > 100 and np.sqrt(np.mean(part[ok] ** 2)) > 0.5
    np.testing.assert_allclose(col(new, "pr_m")[ok], (col(old, "pr_m") - part)[ok], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(col(new, "truth_iono_m")[ok], col(old, "iono_corr_m")[ok])
    assert not col(new, "truth_multipath_m")[ok].any()
    assert new.schema == old.schema
    with pytest.raises(SystemExit):
        mod.main([str(run), "--remove", "ionosphere", "--out", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()
    r = replay(out, out_dir=tmp_path / "rep")
    assert r["filter"]["horizontal_error_m"] != m["filter"]["horizontal_error_m"]


def _bench(name):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_pixel_ablation_rebuilds_the_tracked_pixels_and_replays(recorded, tmp_path):
    """benchmarks/pixel_ablation.py: the ideal pixels are the tracker's to its accuracy, each
    mode keeps the part of the error it names, and a copy replays."""
    import pyarrow.parquet as pq

    mod = _bench("pixel_ablation")
    run, m = recorded
    old = pq.read_table(run / "features.parquet")
    uv = np.column_stack([old.column("u_px").to_numpy(), old.column("v_px").to_numpy()])
    copies = {}
    for mode in ("same", "white", "trackmean", "centred", "shuffle"):
        out = tmp_path / mode
        assert mod.main([str(run), "--mode", mode, "--sigma", "0.3", "--out", str(out)]) == 0
        t = pq.read_table(out / "features.parquet")
        assert t.schema == old.schema and t.num_rows == old.num_rows
        copies[mode] = np.column_stack([t.column("u_px").to_numpy(), t.column("v_px").to_numpy()])
    np.testing.assert_allclose(copies["same"], uv, rtol=0, atol=1e-9)
    # the ideal pixel is where the tracker put the point, to its accuracy (median ~0.2 px)
    tid = old.column("track_id").to_numpy()
    const, varying = uv - copies["centred"], uv - copies["trackmean"]  # ebar and c, by construction
    ideal = copies["trackmean"] - const
    err = np.hypot(*(uv - ideal).T)
    assert 0.02 < np.median(err) < 0.6
    np.testing.assert_allclose(const + varying, uv - ideal, atol=1e-9)
    for i in np.unique(tid)[:50]:  # the constant part is constant along a track, the rest has mean 0
        k = tid == i
        assert np.ptp(const[k], axis=0).max() < 1e-9
        np.testing.assert_allclose(varying[k].mean(axis=0), 0.0, atol=1e-9)
    frame = old.column("frame").to_numpy()
    for k in np.unique(frame)[::7]:  # shuffle: each frame's along-track errors, dealt to other tracks
        f = frame == k
        a, b = np.sort(varying[f], axis=0), np.sort(copies["shuffle"][f] - ideal[f], axis=0)
        np.testing.assert_allclose(a, b, atol=1e-9)
    moved = np.abs(copies["shuffle"] - copies["centred"]).max(axis=1) > 1e-9
    assert moved.mean() > 0.5
    noise = copies["white"] - ideal  # white noise of the asked sigma (N > 2000 rows: 10 % is > 5 sigma)
    assert len(noise) > 2000 and 0.27 < noise.std() < 0.33
    with pytest.raises(SystemExit):
        mod.main([str(run), "--mode", "white", "--sigma", "nan", "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit):
        mod.main([str(run), "--mode", "bogus", "--out", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()
    r = replay(tmp_path / "centred", out_dir=tmp_path / "rep")
    assert r["filter"]["attitude_error_deg"] != m["filter"]["attitude_error_deg"]
    win = _bench("attitude_windows")
    z = win.window_z2(tmp_path / "rep" / "nav.csv", [(0.0, 10.0), (10.0, 20.0), (30.0, 40.0)])
    assert np.isfinite(z[:2]).all() and (z[:2] > 0).all() and np.isnan(z[2]).all()
    with pytest.raises(SystemExit):
        win.main([str(tmp_path / "rep"), "--windows", "10-5"])


def test_landmark_update_every_spends_every_nth_frame_of_a_landmark(recorded, tmp_path):
    """``[filter] landmark_update_every = 2``: about half the camera rows, the same landmarks
    tracked (a landmark not updated in a frame is still seen: it is not dropped as lost)."""
    run, m = recorded
    r = replay(run, ["filter.landmark_update_every=2"], out_dir=tmp_path / "rep")
    used, used0 = r["filter"]["rows"]["cam"]["used"], m["filter"]["rows"]["cam"]["used"]
    assert 0.4 * used0 < used < 0.6 * used0
    cam, cam0 = r["filter"]["camera"], m["filter"]["camera"]
    assert cam["landmarks_dropped_lost"] <= cam0["landmarks_dropped_lost"] + 2
    assert cam["mean_active_landmarks"] >= 0.9 * cam0["mean_active_landmarks"]
