"""The ``outputs`` stage: TUM files read by the real evo, GeoJSON and KML read back, scenario.json."""

import json
import math
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from oins import earth, io
from oins.exchange import EnuOrigin, Track, local_poses, wgs84_lon_lat_h, write_geojson, write_kml
from oins.cli import main

evo_file_interface = pytest.importorskip("evo.tools.file_interface")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.core import sync as evo_sync  # noqa: E402
from evo.core.trajectory import Plane  # noqa: E402

#: The issue's bound: evo's horizontal RMSE equals metrics.json's to 1 cm. The difference comes
#: from the TUM frame being one tangent plane (the vertical tilts by distance / R: 1e-4 rad over
#: the 60 s, 1.8 km run, so a few metres of vertical error leak < 1 mm into the horizontal) and
#: the 1 um printing of TUM.
EVO_TOL_M = 0.01


def _ape(truth_path, est_path, relation=evo_metrics.PoseRelation.translation_part, plane=None):
    ref = evo_file_interface.read_tum_trajectory_file(str(truth_path))
    est = evo_file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = evo_sync.associate_trajectories(ref, est)
    if plane is not None:
        ref.project(plane)
        est.project(plane)
    ape = evo_metrics.APE(relation)
    ape.process_data((ref, est))
    return ape


def test_evo_ape_matches_metrics(nav_run):
    run, m = nav_run
    h = _ape(run / "truth.tum", run / "estimate.tum", plane=Plane.XY)
    rms = m["filter"]["horizontal_error_m"]["rmse"]
    assert rms is not None and rms > 0.1  # a real error to compare, not zero against zero
    assert h.get_statistic(evo_metrics.StatisticsType.rmse) == pytest.approx(rms, abs=EVO_TOL_M)
    # per epoch, against nav.csv's own errors; and the 3-D error
    cols, nav = io.read_csv(run / "nav.csv")
    e, n, u = (nav[:, cols.index(c)] for c in ("err_e_m", "err_n_m", "err_u_m"))
    assert len(h.error) == len(nav)
    assert np.max(np.abs(h.error - np.hypot(e, n))) < EVO_TOL_M
    full = _ape(run / "truth.tum", run / "estimate.tum")
    assert np.max(np.abs(full.error - np.sqrt(e**2 + n**2 + u**2))) < EVO_TOL_M
    # attitude: evo's rotation angle of truth^-1 estimate is the norm of our misalignment
    rot = _ape(run / "truth.tum", run / "estimate.tum", evo_metrics.PoseRelation.rotation_angle_deg)
    phi = np.linalg.norm(np.column_stack([nav[:, cols.index(f"err_phi_{a}_deg")] for a in "enu"]), axis=1)
    assert np.max(np.abs(rot.error - phi)) < 1e-3  # deg; phi is small-angle, printed to 1e-12


def test_evo_ape_command_line(nav_run, tmp_path):
    """The real `evo_ape tum truth.tum estimate.tum` reads the files and prints our RMSE."""
    run, m = nav_run
    env = dict(os.environ, HOME=str(tmp_path))  # evo writes ~/.evo/settings.json on first use
    r = subprocess.run([sys.executable, "-c", "import sys; from evo.cli.entry_points import ape; "
                        "sys.argv = ['evo_ape'] + sys.argv[1:]; ape()", "tum", "truth.tum", "estimate.tum",
                        "--project_to_plane", "xy"], cwd=run, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    rmse = float(re.search(r"rmse\s+([0-9.eE+-]+)", r.stdout).group(1))
    assert rmse == pytest.approx(m["filter"]["horizontal_error_m"]["rmse"], abs=EVO_TOL_M)


def test_tum_header_states_the_frame(nav_run):
    run, _ = nav_run
    head = [ln for ln in (run / "truth.tum").read_text().splitlines() if ln.startswith("#")]
    frame = next(ln for ln in head if "frame:" in ln)
    lat, lon, h = (float(x) for x in re.search(r"lat ([-0-9.]+) deg, lon ([-0-9.]+) deg, h ([-0-9.]+) m", frame).groups())
    cols, truth = io.read_csv(run / "truth.csv")
    assert (lat, lon, h) == pytest.approx((truth[0, 1], truth[0, 2], truth[0, 3]), abs=1e-6)
    assert "WGS84" in frame and "ENU" in frame
    rows = np.loadtxt(run / "truth.tum")
    assert np.abs(rows[0, 1:4]).max() < 1e-6  # the origin is the first truth position
    assert np.allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0)


def test_free_inertial_estimate_without_filter(tmp_path, demo_scenario):
    from oins.scenarios.runner import fly

    sc = demo_scenario.model_copy(update={"camera": None, "terrain": None, "radar_altimeter": None, "filter": None})
    m = fly(sc, tmp_path, duration_s=30.0, report=False)
    assert m["outputs"]["estimate"] == "free_inertial"
    h = _ape(tmp_path / "truth.tum", tmp_path / "estimate.tum", plane=Plane.XY)
    assert h.error[-1] == pytest.approx(m["free_inertial"]["horizontal_error_final_m"], abs=EVO_TOL_M)
    assert m["free_inertial"]["horizontal_error_final_m"] > 0.1
    # truth-table rate (10 Hz)
    assert len(h.error) == 301
    # no IMU: the truth alone
    sc2 = sc.model_copy(update={"imu": None, "gnss": None, "baro": None})
    m2 = fly(sc2, tmp_path / "bare", duration_s=5.0, report=False)
    assert m2["outputs"]["estimate"] is None
    assert (tmp_path / "bare" / "truth.tum").exists() and not (tmp_path / "bare" / "estimate.tum").exists()


def test_geojson_and_kml_read_back(nav_run):
    run, m = nav_run
    doc = json.loads((run / "track.geojson").read_text())
    assert doc["type"] == "FeatureCollection"
    lines = {f["properties"]["name"]: f for f in doc["features"] if f["geometry"]["type"] == "LineString"}
    assert {"truth", "estimate"} <= set(lines)
    assert lines["estimate"]["properties"]["source"] == "filter"
    # RFC 7946: [lon, lat, h]; the truth track at the estimate's epochs = truth.csv every 10th row
    c = np.array(lines["truth"]["geometry"]["coordinates"])
    cols, truth = io.read_csv(run / "truth.csv")
    ref = truth[::10]
    assert c.shape == (len(ref), 3)
    assert np.allclose(c[:, 0], ref[:, cols.index("lon_deg")], atol=2e-8)
    assert np.allclose(c[:, 1], ref[:, cols.index("lat_deg")], atol=2e-8)
    assert np.allclose(c[:, 2], ref[:, cols.index("h_m")], atol=1e-3)
    assert np.all(np.abs(c[:, 0]) <= 180) and np.all(np.abs(c[:, 1]) <= 90)
    # KML: the same tracks, lon,lat,alt triples
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(run / "track.kml").getroot()
    pms = {pm.find("k:name", ns).text: pm for pm in root.iter("{http://www.opengis.net/kml/2.2}Placemark")}
    assert {"truth", "estimate"} <= set(pms)
    kc = np.array([[float(v) for v in t.split(",")]
                   for t in pms["truth"].find("k:LineString/k:coordinates", ns).text.split()])
    assert np.allclose(kc, c, atol=1e-7)
    est = np.array(lines["estimate"]["geometry"]["coordinates"])
    _, nav = io.read_csv(run / "nav.csv")
    assert np.allclose(est[:, :2], nav[:, [2, 1]], atol=2e-8)


def test_outages_and_rejections_become_features(tmp_path, demo_scenario):
    """Total jamming (no satellite tracked) and a 40 m step on one high satellite (its rows
    rejected) show up as an outage track and rejection points in the GeoJSON and KML."""
    from oins.scenarios.runner import fly
    from oins.sensors.gnss.config import GnssJammingFault, GnssStepFault

    sc = demo_scenario.model_copy(update={"camera": None, "terrain": None, "radar_altimeter": None})
    fly(sc, tmp_path / "probe", duration_s=2.0, report=False)
    cols, g = io.read_table(tmp_path / "probe" / "gnss")
    gps_high = (g[:, cols.index("system")] == 1) & (g[:, cols.index("el_deg")] > 40)
    prn = int(g[gps_high, cols.index("prn")][0])
    faults = [GnssJammingFault(kind="gnss_jamming", start_s=20.0, end_s=30.0, js_start_db=90.0, js_end_db=90.0),
              GnssStepFault(kind="gnss_step", system="GPS", prn=prn, start_s=40.0, end_s=45.0, step_m=40.0)]
    fly(sc.model_copy(update={"faults": faults}), tmp_path / "run", duration_s=50.0, report=False)
    doc = json.loads((tmp_path / "run" / "track.geojson").read_text())
    out = [f for f in doc["features"] if f["properties"].get("name") == "gnss-outage"]
    assert len(out) == 1
    # from the jammer's start to the re-acquisition a few seconds after it stops
    assert 19.0 <= out[0]["properties"]["t_start_s"] <= 21.0 and 29.0 <= out[0]["properties"]["t_end_s"] < 40.0
    rej = [f for f in doc["features"] if f["properties"].get("kind") == "filter rejection"]
    assert rej and all(40.0 <= f["properties"]["t_s"] <= 46.0 for f in rej)
    assert any(f"GPS {prn}" in f["properties"]["name"] for f in rej)
    assert all(f["geometry"]["type"] == "Point" and len(f["geometry"]["coordinates"]) == 3 for f in rej)
    kml = (tmp_path / "run" / "track.kml").read_text()
    assert "gnss-outage" in kml and f"GPS {prn}" in kml
    ET.fromstring(kml)


def test_pz90_tracks_are_written_on_wgs84(tmp_path):
    """RFC 7946 positions are WGS-84: a PZ-90.11 track is moved by the Helmert transformation
    (decimetres), not relabelled."""
    lat = np.radians([45.0, 45.01])
    lon = np.radians([45.0, 45.02])
    h = np.array([4000.0, 4010.0])
    tr = Track("truth", np.array([0.0, 1.0]), lat, lon, h, earth.PZ90)
    llh = wgs84_lon_lat_h(tr)
    xyz_w = np.column_stack(earth.geodetic_to_ecef(np.radians(llh[:, 1]), np.radians(llh[:, 0]), llh[:, 2],
                                                   earth.WGS84))
    xyz_p = np.column_stack(earth.geodetic_to_ecef(lat, lon, h, earth.PZ90))
    assert np.allclose(xyz_w, earth.pz90_to_wgs84(xyz_p), atol=1e-6)
    moved = np.linalg.norm(xyz_w - xyz_p, axis=1)
    assert np.all((moved > 0.02) & (moved < 1.0))
    write_geojson(tmp_path / "t.geojson", [tr])
    c = np.array(json.loads((tmp_path / "t.geojson").read_text())["features"][0]["geometry"]["coordinates"])
    assert np.allclose(c, llh, atol=1e-7)
    write_kml(tmp_path / "t.kml", [tr])
    ET.parse(tmp_path / "t.kml")


def test_local_poses_are_exact_and_rotate_with_the_frame():
    """ECEF-exact positions (no flat-Earth error 50 km away) and the attitude in the origin's axes."""
    from oins.rotations import C_nb_from_euler, dcm_from_quat, quat_from_dcm

    o = EnuOrigin(math.radians(45.0), math.radians(45.0), 4000.0, earth.WGS84)
    lat, lon = np.radians([45.0, 45.45]), np.radians([45.0, 45.0])
    q = quat_from_dcm(C_nb_from_euler(np.zeros(2), np.zeros(2), np.zeros(2)))  # level, nose north
    tr = Track("x", np.array([0.0, 1.0]), lat, lon, np.array([4000.0, 4000.0]), earth.WGS84, q)
    pos, q0 = local_poses(tr, o)
    x, y, z = earth.geodetic_to_ecef(lat[1], lon[1], 4000.0)
    x0, y0, z0 = earth.geodetic_to_ecef(lat[0], lon[0], 4000.0)
    assert np.linalg.norm(pos[1]) == pytest.approx(math.dist((x, y, z), (x0, y0, z0)), abs=1e-6)
    # 50 km north the local level is pitched down by the angle between the normals, in the origin's frame
    C = dcm_from_quat(q0[1])
    nose_in_0 = C[:, 1]
    tilt = math.atan2(-nose_in_0[2], nose_in_0[1])
    assert tilt == pytest.approx(math.radians(0.45), rel=0.01)


def test_scenario_json_reads_back(nav_run, demo_scenario):
    from oins.scenarios.runfiles import RunFolder

    run, _ = nav_run
    sc = RunFolder(run).scenario()
    # field by field (a JSON array reads back as a list where the file's TOML array gave a tuple)
    expected = demo_scenario.model_copy(update={"camera": None, "terrain": None, "radar_altimeter": None})
    assert sc.model_dump() == expected.model_dump()
def test_oins_export_of_a_run(tmp_path, camera_run, capsys):
    """Every sensor log of a real run (imu, gnss, baro, radalt, features) exports to CSV and
    reads back to the Parquet values exactly."""
    run, _ = camera_run
    assert main(["export", str(run), "--csv", "--out", str(tmp_path / "csv")]) == 0
    stems = sorted(p.stem for p in run.glob("*.parquet"))
    assert {"imu", "gnss", "baro", "radalt", "features"} <= set(stems)
    for stem in stems:
        cols_p, p = io.read_table(run / f"{stem}.parquet")
        cols_c, c = io.read_csv(tmp_path / "csv" / f"{stem}.csv")
        assert cols_c == cols_p, stem
        assert np.array_equal(np.isnan(c), np.isnan(p)), stem
        assert np.array_equal(np.nan_to_num(c).view(np.int64), np.nan_to_num(p).view(np.int64)), stem
    capsys.readouterr()
    assert main(["export", str(tmp_path / "nowhere"), "--csv"]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_rendered_run_writes_the_landmark_map(camera_run):
    """A rendered run's landmarks: one CSV row and one GeoJSON point each, every one scored
    against its ray-cast truth, metres-level errors."""
    out, m = camera_run
    rows = np.genfromtxt(out / "landmarks.csv", delimiter=",", names=True)
    gj = json.loads((out / "landmarks.geojson").read_text())
    mp = m["mapping"]
    assert {"landmarks.csv", "landmarks.geojson"} <= set(m["files"])
    assert len(np.atleast_1d(rows)) == mp["count"] == len(gj["features"]) == m["filter"]["camera"]["landmarks_started"] > 0
    assert mp["scored"] == mp["count"] and np.all(np.isfinite(np.atleast_1d(rows)["nees"]))
    assert mp["horizontal_error_95_m"] < 30.0 and mp["vertical_error_95_m"] < 30.0


def test_truth_track_by_blocks_is_the_whole_interpolation_bit_for_bit(monkeypatch):
    """The truth's attitude interpolated a block of times at a time (rotations built only over
    the bracketing samples) equals the Slerp over the whole truth, sorted or not, on samples or not."""
    from scipy.spatial.transform import Rotation, Slerp

    from oins.scenarios import outputs
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import generate

    truth = generate(load_scenario("demo").route.spec(), duration_s=60.0)
    rng = np.random.default_rng(3)
    rot = Rotation.from_matrix(truth.C_nb)
    for t in (truth.t_s[::10], np.sort(rng.uniform(-1.0, 61.0, 800)), rng.uniform(0.0, 60.0, 500)):
        tc = np.clip(t, truth.t_s[0], truth.t_s[-1])
        want = Slerp(truth.t_s, rot)(tc).as_quat()
        k = np.rint(np.interp(tc, truth.t_s, np.arange(len(truth.t_s)))).astype(int)
        on = np.abs(truth.t_s[k] - tc) < 1e-9
        want[on] = rot[k[on]].as_quat()
        for block in (7, 1 << 15):
            monkeypatch.setattr(outputs, "TRUTH_TRACK_BLOCK", block)
            got = outputs.truth_track(truth, t).q_nb_wxyz
            np.testing.assert_array_equal(got, np.column_stack([want[:, 3], want[:, :3]]))
