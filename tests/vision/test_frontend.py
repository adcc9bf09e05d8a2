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

from oins.io import read_csv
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
    cols, data = read_csv(tmp_path / "features.csv")
    assert tuple(cols) == FEATURE_COLUMNS and len(data) > 0
    # without a [camera] section the stage does nothing
    metrics = fly(parse_scenario(_demo()), tmp_path / "nocam", duration_s=1.0)
    assert "vision" not in metrics and not (tmp_path / "nocam" / "features.csv").exists()
