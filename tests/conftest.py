"""Shared fixtures: scenario truths are expensive, so they are built once per session."""

import os

import pytest

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


@pytest.fixture(scope="session", autouse=True)
def _frame_cache_in_tmp(tmp_path_factory):
    """``oins fly`` caches rendered frames (oins.render.cache): the tests' runs use a folder of
    their own session, never the user's ~/.cache (and runs of one session share it, as a sweep would)."""
    old = {k: os.environ.get(k) for k in ("OINS_FRAME_CACHE", "OINS_TILE_CACHE")}
    os.environ["OINS_FRAME_CACHE"] = str(tmp_path_factory.mktemp("frame-cache"))
    os.environ["OINS_TILE_CACHE"] = "off"  # terrain tiles: built in every test (the cache has tests of its own)
    yield
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def seed_male():
    from oins.scenarios.schema import load_scenario

    return load_scenario("seed-male")


@pytest.fixture(scope="session")
def seed_male_truth(seed_male):
    """Whole seed-male route truth at 0.01 s (about 7 s to build)."""
    from oins.scenarios.trajectory import generate

    return generate(seed_male.route.spec())


@pytest.fixture(scope="session")
def demo_scenario():
    from oins.scenarios.schema import load_scenario

    return load_scenario("demo")


@pytest.fixture(scope="session")
def demo_truth(demo_scenario):
    from oins.scenarios.trajectory import generate

    return generate(demo_scenario.route.spec())


@pytest.fixture(scope="session")
def seed_male_truth_x2(seed_male):
    """Whole seed-male route truth sampled twice per 0.01 s step (for IMU increments; about 12 s)."""
    from oins.scenarios.trajectory import generate

    return generate(seed_male.route.spec(), oversample=2)


@pytest.fixture(scope="session")
def seed_male_ideal_imu(seed_male_truth_x2):
    """Ideal 100 Hz IMU increments of the whole seed-male route."""
    from oins.sensors.imu import simulate

    return simulate(seed_male_truth_x2, oversample=2)


@pytest.fixture(scope="session")
def gnss_seed_male_run():
    """(scenario, truth, measurements, SPP track) of seed-male, nominal errors, epochs every 10 s."""
    import dataclasses

    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate
    from oins.sensors.gnss.stage import rng_streams, simulate_scenario

    sc = load_scenario("seed-male")
    spec = dataclasses.replace(sc.route.spec(), time_step_s=0.1)
    truth = generate(spec)
    meas, track = simulate_scenario(sc, truth, rng_streams(sc.seed), epoch_step_s=10.0)
    return sc, truth, meas, track


@pytest.fixture(scope="session")
def make_tiny_dataset():
    """``make(root)``: see :func:`_make_tiny_dataset`."""
    return _make_tiny_dataset


def _make_tiny_dataset(root):
    """Write a minimal valid ``oins dataset`` folder (2 frames of 32 x 24 px, 1 pair) without
    rendering; returns ``{relative path: bytes}`` of its files (for tests of the reader)."""
    import json
    from pathlib import Path

    import cv2
    import numpy as np

    from oins import io
    from oins.vision.dataset import CORR_COLUMNS, FORMAT, POSE_COLUMNS

    root = Path(root)
    names = ["1000.png", "2000.png"]
    info = {"format": FORMAT, "frames": 2, "width_px": 32, "height_px": 24,
            "K": [[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]],
            "pairs": [{"frame1": names[0], "frame2": names[1], "correspondences": "1000_2000.csv"}]}
    cam = root / "mav0" / "cam0"
    (cam / "data").mkdir(parents=True)
    (cam / "depth").mkdir()
    (root / "mav0" / "correspondences").mkdir()
    for k, n in enumerate(names):
        cv2.imwrite(str(cam / "data" / n), np.full((24, 32, 3), 50 * k, np.uint8))
        cv2.imwrite(str(cam / "depth" / (n[:-4] + ".tiff")), np.full((24, 32), 4000.0 + k, np.float32))
    rows = [f"{n[:-4]},{k:.1f},1,2,3,1,0,0,0,45,45,4000,0,0,0" for k, n in enumerate(names)]
    (cam / "poses.csv").write_text(",".join(POSE_COLUMNS) + "\n" + "\n".join(rows) + "\n")
    io.write_csv(root / "mav0" / "correspondences" / "1000_2000.csv", CORR_COLUMNS, np.ones((3, len(CORR_COLUMNS))))
    (root / "dataset.json").write_text(json.dumps(info))
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}
