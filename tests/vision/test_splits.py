"""`oins dataset --split viewpoint|illumination`: the right pose sets, exact correspondences, the detectors table."""

from __future__ import annotations

import datetime as dt
import json
import math

import numpy as np
import pytest

from oins import earth
from oins.cli import main
from oins.errors import ValidationError
from oins.render.camera import PinholeCamera
from oins.render.pose import camera_pose_from_body, world_to_pixel
from oins.scenarios.schema import load_scenario
from oins.testing import small_demo_toml
from oins.vision import splits
from oins.vision.dataset import Dataset, generate_dataset

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")



def _reference(lat_deg=45.0, lon_deg=45.0, h_m=4000.0, heading_deg=30.0):
    from oins.rotations import C_nb_from_euler

    ell = earth.WGS84
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    r = np.array(earth.geodetic_to_ecef(lat, lon, h_m, ell))
    C_eb = earth.C_en(lat, lon) @ C_nb_from_euler(0.0, 0.0, math.radians(heading_deg))
    ground = np.array(earth.geodetic_to_ecef(lat, lon, 0.0, ell))  # nadir camera: the centre sees this point
    return splits.BodyPose(r, C_eb), ground, ell


def test_viewpoint_poses():
    cam = PinholeCamera.from_fov(320, 240, 64.0)
    body, ground, ell = _reference()
    centre = np.array([159.5, 119.5])
    for name, kind, value in splits.VIEWPOINT_VARIANTS:
        v = splits.viewpoint_pose(body, ground, cam, ell, kind, value)
        lat, lon, h, roll, pitch, heading = v.geodetic_and_euler(ell)
        pos, C_ec = camera_pose_from_body(v.r_e_m, v.C_eb, cam)
        if kind == "range":  # the same ground point at the image centre, from value x the range
            assert np.linalg.norm(pos - ground) == pytest.approx(value * 4000.0, rel=1e-9)
            np.testing.assert_allclose(world_to_pixel(ground[None], pos, C_ec, cam)[0][0], centre, atol=1e-6)
        elif kind == "bank":  # rolled about the nose, same place
            np.testing.assert_allclose(v.r_e_m, body.r_e_m)
            assert math.degrees(roll) == pytest.approx(value, abs=1e-9)
            assert math.degrees(heading) == pytest.approx(30.0, abs=1e-9) and abs(pitch) < 1e-12
        else:  # moved forward along the heading by (1 - overlap) of the along-track footprint
            d = v.r_e_m - body.r_e_m
            d_n = earth.C_en(math.radians(45.0), math.radians(45.0)).T @ d
            footprint = 2 * 4000.0 * math.tan(0.5 * cam.vfov_rad)  # nose = image up/down for the nadir mount
            assert np.linalg.norm(d) == pytest.approx((1 - value) * footprint, rel=1e-9)
            assert math.degrees(math.atan2(d_n[0], d_n[1])) == pytest.approx(30.0, abs=1e-6)


def test_illumination_start_times():
    start = dt.datetime(2018, 9, 13, 8, 0, tzinfo=dt.timezone.utc)
    assert splits.illumination_start(start, 45.0, "solar_hour", 8.0) == dt.datetime(2018, 9, 13, 5, 0,
                                                                                   tzinfo=dt.timezone.utc)
    assert splits.illumination_start(start, 45.0, "solar_hour", 16.0) == dt.datetime(2018, 9, 13, 13, 0,
                                                                                    tzinfo=dt.timezone.utc)
    assert splits.illumination_start(start, 45.0, "days", 182.0) == dt.datetime(2019, 3, 14, 8, 0,
                                                                               tzinfo=dt.timezone.utc)


def test_bad_split_name_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["dataset", "demo", "--out", str(tmp_path / "d"), "--duration", "1", "--split", "weather"])
    assert exc.value.code == 2
    assert "--split" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    with pytest.raises(ValidationError, match="--split"):
        generate_dataset(None, tmp_path / "d", split="weather")
    assert not (tmp_path / "d").exists()


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("splits")
    toml = small_demo_toml(d / "sc.toml")
    sc = load_scenario(toml)
    out = {}
    for split in ("viewpoint", "illumination"):
        out[split] = generate_dataset(sc, d / split, duration_s=1.0, max_frames=1, split=split)
    return d, sc, out


def test_viewpoint_split_pairs_and_correspondences(made):
    d, sc, out = made
    info = out["viewpoint"]
    assert info["split"] == "viewpoint" and info["frames"] == 1 + len(splits.VIEWPOINT_VARIANTS)
    assert [p["variant"] for p in info["pairs"]] == [v[0] for v in splits.VIEWPOINT_VARIANTS]
    ds = Dataset(d / "viewpoint")
    ref = ds.pairs[0]["frame1"]
    assert all(p["frame1"] == ref for p in ds.pairs)
    p_ref, _ = ds.pose(ref)
    for pair in ds.pairs:
        c = ds.correspondences(pair)
        vis = c[:, 7] > 0
        assert vis.mean() > 0.3, pair["variant"]  # the same ground, seen again
        uv2, ok = ds.warp(pair).forward(c[vis, :2])  # depth maps + poses agree with the mesh
        assert np.median(np.linalg.norm(uv2[ok] - c[vis][ok, 2:4], axis=1)) < 0.05
        p2, _ = ds.pose(pair["frame2"])
        assert np.linalg.norm(p2 - p_ref) > 100.0 or "bank" in pair["variant"]


def test_illumination_split_same_poses_other_times(made):
    d, sc, out = made
    info = out["illumination"]
    assert info["split"] == "illumination"
    names = [p["variant"] for p in info["pairs"]]
    assert names == [v[0] for v in splits.ILLUMINATION_VARIANTS]
    ds = Dataset(d / "illumination")
    start = sc.route.start_time_utc
    for pair in ds.pairs:
        pa, Ca = ds.pose(pair["frame1"])
        pb, Cb = ds.pose(pair["frame2"])
        np.testing.assert_array_equal(pa, pb)
        np.testing.assert_array_equal(Ca, Cb)
        c = ds.correspondences(pair)
        vis = c[:, 7] > 0
        assert vis.mean() > 0.95
        np.testing.assert_allclose(c[vis, 2:4], c[vis, :2], atol=1e-3)  # identity: the same pose
        t2 = int(pair["frame2"][:-4])
        want = dt.datetime.fromisoformat(info["variants_start_time_utc"][pair["variant"]])
        assert want != start
        assert abs(t2 - int(want.timestamp() * 1e9) - (int(pair["frame1"][:-4]) - int(start.timestamp() * 1e9))) < 10


def test_detectors_table_per_split_at_a_fixed_budget(made, tmp_path, capsys):
    d, _, _ = made
    for split in ("viewpoint", "illumination"):
        rep_dir = tmp_path / split
        assert main(["detectors", str(d / split), "--detectors", "harris,orb", "--budgets", "150",
                     "--out", str(rep_dir)]) == 0
        text = capsys.readouterr().out
        assert f"split {split}, budget 150 keypoints" in text and "mAP" in text
        rep = json.loads((rep_dir / "detectors.json").read_text())
        block = rep["splits"][split]["150"]
        assert set(block["ranking"]) == {"harris", "orb"}
        for name, a in block["detectors"].items():
            assert a["kp1"] <= 150 and a["kp2"] <= 150
            assert 0.0 <= a["map"] <= 1.0 and 0.0 <= a["repeatability"] <= 1.0
        assert set(block["variants"]) == {p["variant"] for p in json.loads((d / split / "dataset.json").read_text())["pairs"]}
