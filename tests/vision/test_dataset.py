"""`oins dataset` (EuRoC layout, read back by evo and OpenCV, resumable after a kill) and `oins detectors`."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from oins.cli import main
from oins.testing import small_demo_toml
from oins.scenarios.schema import load_scenario
from oins.vision.dataset import Dataset, generate_dataset
from oins.vision.evaluation import evaluate_dataset

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

DURATION = "9.5"  # 20 frames at 2 Hz


def _toml(path: Path) -> Path:
    # noise-free frames (the electron sensor off): these tests check the dataset pipeline and the
    # evaluation against bounds set on clean frames; with the sensor's shot and read noise the
    # Harris repeatability / MMA@3 of the same dataset read 0.54 / 0.80 (tests/render/test_sensor.py
    # covers the noise itself)
    return small_demo_toml(path, sensor="off")


def _hashes(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("dataset")
    toml = _toml(d / "sc.toml")
    full = d / "full"
    info = generate_dataset(load_scenario(toml), full, duration_s=float(DURATION))
    return d, toml, full, info


def test_layout_and_counts(work):
    _, _, full, info = work
    assert info["frames"] == 20 and len(info["pairs"]) == 19 + 18
    mav = full / "mav0"
    assert len(list((mav / "cam0" / "data").glob("*.png"))) == 20
    assert len(list((mav / "cam0" / "depth").glob("*.tiff"))) == 20
    for f in ("cam0/data.csv", "cam0/sensor.yaml", "imu0/data.csv", "imu0/sensor.yaml",
              "state_groundtruth_estimate0/data.csv", "cam0/poses.csv"):
        assert (mav / f).is_file(), f
    lines = (mav / "cam0" / "data.csv").read_text().splitlines()
    assert lines[0] == "#timestamp [ns],filename" and len(lines) == 21
    t0, name0 = lines[1].split(",")
    assert name0 == f"{t0}.png"
    # 2 Hz: 0.5 s apart in ns
    assert int(lines[2].split(",")[0]) - int(t0) == 500_000_000


def test_evo_reads_the_ground_truth(work):
    from evo.tools import file_interface

    _, _, full, _ = work
    traj = file_interface.read_euroc_csv_trajectory(str(full / "mav0" / "state_groundtruth_estimate0" / "data.csv"))
    assert traj.num_poses == 951  # 9.5 s at 100 Hz, both ends
    # 110 km/h in a straight line for 9.5 s, level
    dist = np.linalg.norm(traj.positions_xyz[-1] - traj.positions_xyz[0])
    assert dist == pytest.approx(110 / 3.6 * 9.5, rel=1e-3)
    np.testing.assert_allclose(traj.positions_xyz[:, 2], 0.0, atol=0.05)
    np.testing.assert_allclose(traj.timestamps[1] - traj.timestamps[0], 0.01, atol=1e-6)


def test_opencv_reads_images_and_intrinsics(work):
    _, _, full, info = work
    ds = Dataset(full)
    name = ds.pairs[0]["frame1"]
    img = cv2.imread(str(full / "mav0" / "cam0" / "data" / name), cv2.IMREAD_COLOR)
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    fs = cv2.FileStorage(str(full / "mav0" / "cam0" / "sensor.yaml"), cv2.FILE_STORAGE_READ)
    K = np.array(info["K"])
    intr = [fs.getNode("intrinsics").at(i).real() for i in range(4)]
    np.testing.assert_allclose(intr, [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    T = np.array([fs.getNode("T_BS").getNode("data").at(i).real() for i in range(16)]).reshape(4, 4)
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]))  # nadir camera mount
    assert fs.getNode("resolution").at(0).real() == 320
    depth = ds.depth(name)
    assert depth.dtype == np.float32 and 3000 < np.median(depth) < 4000


def test_sensor_yaml_loads_with_pyyaml_and_opencv_with_euroc_keys(work):
    """Every sensor.yaml: PyYAML safe_load and OpenCV FileStorage read the same EuRoC keys."""
    import yaml

    from oins.sensors.imu import GRADES

    _, _, full, info = work
    mav = full / "mav0"
    want = {
        "cam0": {"sensor_type", "comment", "T_BS", "rate_hz", "resolution", "camera_model", "intrinsics",
                 "distortion_model", "distortion_coefficients"},
        "imu0": {"sensor_type", "comment", "T_BS", "rate_hz", "gyroscope_noise_density", "gyroscope_random_walk",
                 "accelerometer_noise_density", "accelerometer_random_walk"},
        "state_groundtruth_estimate0": {"sensor_type", "comment", "T_BS"},
    }
    docs = {}
    for sensor, keys in want.items():
        path = mav / sensor / "sensor.yaml"
        doc = yaml.safe_load(path.read_text())
        docs[sensor] = doc
        assert keys <= set(doc), (sensor, keys - set(doc))
        T = np.array(doc["T_BS"]["data"], float).reshape(doc["T_BS"]["rows"], doc["T_BS"]["cols"])
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        assert fs.isOpened()
        T_cv = np.array([fs.getNode("T_BS").getNode("data").at(i).real() for i in range(16)]).reshape(4, 4)
        np.testing.assert_array_equal(T, T_cv)
        assert fs.getNode("sensor_type").string() == doc["sensor_type"]
        fs.release()
    cam, imu = docs["cam0"], docs["imu0"]
    assert isinstance(cam["rate_hz"], int) and cam["rate_hz"] == 2
    assert isinstance(imu["rate_hz"], int) and imu["rate_hz"] == 100
    assert cam["resolution"] == [320, 240] and cam["camera_model"] == "pinhole"
    assert cam["distortion_model"] == "radial-tangential" and len(cam["distortion_coefficients"]) == 4
    K = np.array(info["K"])
    np.testing.assert_allclose(cam["intrinsics"], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], rtol=1e-15)
    g = GRADES["tactical"]  # the scenario has no [imu]: the section's default grade
    assert imu["gyroscope_noise_density"] == pytest.approx(g.gyro_arw_rad_sqrts[0]) and g.gyro_arw_rad_sqrts[0] > 0
    assert imu["accelerometer_noise_density"] == pytest.approx(g.accel_vrw_mps_sqrts[0]) and g.accel_vrw_mps_sqrts[0] > 0
    assert imu["gyroscope_random_walk"] == pytest.approx(g.gyro_gm_sigma_radps[0] * np.sqrt(2 / g.gyro_gm_tau_s[0]))
    assert imu["accelerometer_random_walk"] > 0


@pytest.mark.parametrize("extra,key", [("dist_coeffs = [-0.1, 0.0, 0.0, 0.0, 0.01]", "camera.dist_coeffs"),
                                       ("frame_rate_hz = 2.5", "camera.frame_rate_hz")])
def test_dataset_refuses_what_euroc_cannot_state(tmp_path, capsys, extra, key):
    toml = _toml(tmp_path / "sc.toml")
    text = toml.read_text().replace('frame_rate_hz = 2.0', "" if "frame_rate" in extra else 'frame_rate_hz = 2.0')
    toml.write_text(text.replace("[camera]", "[camera]\n" + extra))
    out = tmp_path / "ds"
    assert main(["dataset", str(toml), "--out", str(out), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_mesh_correspondences_agree_with_depth_maps(work):
    _, _, full, _ = work
    ds = Dataset(full)
    for pair in ds.pairs[:3]:
        c = ds.correspondences(pair)
        vis = c[:, 7] > 0
        assert vis.mean() > 0.8  # 0.5-1 s apart, most of the frame is seen by both
        uv2, ok = ds.warp(pair).forward(c[vis, :2])
        d = np.linalg.norm(uv2[ok] - c[vis][ok, 2:4], axis=1)
        assert ok.mean() > 0.95 and np.median(d) < 0.05


def test_killed_half_way_then_rerun_gives_identical_files(work):
    d, toml, full, _ = work
    part = d / "part"
    env = dict(os.environ, PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "osmesa"))
    proc = subprocess.Popen([sys.executable, "-m", "oins.cli", "dataset", str(toml), "--out", str(part),
                             "--duration", DURATION], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    frames = part / "mav0" / "cam0" / "data"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if frames.is_dir() and len(list(frames.glob("*.png"))) >= 6:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the generator finished before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    n_done = len(list(frames.glob("*.png")))
    assert 6 <= n_done < 20
    assert not (part / "dataset.json").exists()
    # what is there is whole: every PNG written decodes
    for p in frames.glob("*.png"):
        assert cv2.imread(str(p)) is not None
    generate_dataset(load_scenario(toml), part, duration_s=float(DURATION))
    assert _hashes(part) == _hashes(full)


def test_detectors_rank_on_the_dataset(work, tmp_path):
    _, _, full, _ = work
    ds = Dataset(full)
    rep = evaluate_dataset(ds, ["harris", "orb", "akaze"], n_max=300)
    assert set(rep["ranking"]) | set(rep["skipped"]) == {"harris", "orb", "akaze"}
    h = rep["detectors"]["harris"]
    assert rep["pairs"] == 37 and h["pairs"] == 37
    assert h["repeatability"] > 0.6 and h["mma"]["3"] > 0.9
    assert rep["correspondence_check_px"] < 0.05  # depth-map correspondences = mesh ray casting
    assert main(["detectors", str(full), "--detectors", "harris,orb", "--out", str(tmp_path / "rep")]) == 0
    out = json.loads((tmp_path / "rep" / "detectors.json").read_text())
    assert out["ranking"][0] in ("harris", "orb")
    assert (tmp_path / "rep" / "detectors.png").stat().st_size > 1000
    assert main(["detectors", str(tmp_path), "--out", str(tmp_path / "x")]) == 2  # not a dataset


def _corrupt_poses(root: Path) -> None:
    (root / "mav0" / "cam0" / "poses.csv").unlink()


def _truncate_correspondences(root: Path) -> None:
    p = sorted((root / "mav0" / "correspondences").glob("*.csv"))[0]
    p.write_text(p.read_text()[:300])


def _drop_image(root: Path) -> None:
    sorted((root / "mav0" / "cam0" / "data").glob("*.png"))[0].unlink()


def _drop_depth(root: Path) -> None:
    sorted((root / "mav0" / "cam0" / "depth").glob("*.tiff"))[0].unlink()


def _meta_without_k(root: Path) -> None:
    (root / "dataset.json").write_text('{"format": "oins-euroc-1"}')


def _meta_not_an_object(root: Path) -> None:
    (root / "dataset.json").write_text("[1, 2]")


@pytest.mark.parametrize("damage", [_corrupt_poses, _truncate_correspondences, _drop_image, _drop_depth,
                                    _meta_without_k, _meta_not_an_object])
def test_detectors_on_a_damaged_dataset_give_one_line(work, tmp_path, capfd, damage):
    import shutil

    _, _, full, _ = work
    root = tmp_path / "ds"
    shutil.copytree(full, root)
    damage(root)
    capfd.readouterr()
    assert main(["detectors", str(root), "--detectors", "harris", "--out", str(tmp_path / "rep")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("oins: error: ") and str(root) in err[0], err


def test_rerun_with_other_settings_refuses_instead_of_mixing_frames(work, tmp_path, capfd):
    # before: the old frames were "resumed" under the new scenario's poses and dataset.json
    import shutil

    _, toml, full, _ = work
    root = tmp_path / "ds"
    shutil.copytree(full, root)
    before = _hashes(root)
    capfd.readouterr()
    assert main(["dataset", str(toml), "--out", str(root), "--duration", DURATION, "--seed", "3"]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings" in err[0], err
    assert _hashes(root) == before
