"""Malformed inputs at every entry point: exit status 2, one line naming the file and the key
or line, no traceback, nothing written (issue 13). One test per class of bad input, most
run in-process through ``oins.cli.main`` (the checks come before any work, so each takes
well under a second); the signals and the disk-full cases run ``oins`` in a subprocess."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path

import pytest

from oins.cli import main

DEMO = resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text(encoding="utf-8")
#: the demo without camera, terrain and radar altimeter (a run that is not refused is short)
LIGHT = DEMO.split("\n[radar_altimeter]")[0] + "\n"
DATA = resources.files("oins.sensors.gnss").joinpath("data")


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def _run(argv) -> int:
    try:
        return main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        return exc.code


def refused(capsys, argv, out: Path, *words: str) -> str:
    """Run ``oins argv``; assert exit 2, one stderr line containing ``words``, ``out`` not created."""
    rc = _run(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert not out.exists(), sorted(p.name for p in out.rglob("*"))
    return lines[0]


def fly_refused(capsys, tmp_path, toml: str, *words: str, extra=("--duration", "2")) -> str:
    sc = tmp_path / "bad.toml"
    sc.write_text(toml)
    out = tmp_path / "out"
    return refused(capsys, ["fly", sc, "--out", out, *extra], out, str(sc), *words)


# --- scenario values: strict types, finite numbers ------------------------------------------------


@pytest.mark.parametrize("toml, key", [
    (_sub(DEMO, "width_px = 640", 'width_px = "640"'), "camera.width_px"),
    (_sub(LIGHT, "rate_hz = 1.0", "rate_hz = true"), "gnss.rate_hz"),
    (_sub(LIGHT, 'oscillator = "TCXO"', 'oscillator = "TCXO"\nglonass_isb_m = nan'), "gnss.glonass_isb_m"),
    (_sub(LIGHT, 'oscillator = "TCXO"', 'oscillator = "TCXO"\nclock_bias0_s = inf'), "gnss.clock_bias0_s"),
    (LIGHT + '[[faults]]\nkind = "gnss_wave"\nprn = 5\nstart_s = 1.0\nc1_mps = inf\n', "faults[0].c1_mps"),
    (_sub(DEMO, "preview_frames = 3", "preview_frames = 3\nlever_arm_b_m = [nan, 0.0, 0.0]"),
     "camera.lever_arm_b_m[0]"),
    (_sub(LIGHT, "gate_probability = 1e-3", "gate_probability = -inf"), "filter.gate_probability"),
    (_sub(LIGHT, "noise_pa = 1.5", 'noise_pa = "1.5"'), "baro.noise_pa"),
    (_sub(LIGHT, 'grade = "tactical"', 'grade = "tactical"\ngyro_bias_deg_h = [1.0, nan, 0.0]'),
     "imu.gyro_bias_deg_h[1]"),
    (_sub(LIGHT, "pseudorange = true", "pseudorange = 1"), "filter.pseudorange"),
    (_sub(LIGHT, "seed = 7", "seed = 7.0"), "seed"),
])
def test_scenario_types_and_finite_numbers(capsys, tmp_path, toml, key):
    line = fly_refused(capsys, tmp_path, toml, f"key '{key}'")
    assert "expected" in line


def test_fault_on_a_satellite_that_does_not_exist(capsys, tmp_path):
    toml = LIGHT + '[[faults]]\nkind = "gnss_step"\nprn = 40\nstart_s = 1.0\nstep_m = 30.0\n'
    line = fly_refused(capsys, tmp_path, toml, "key 'faults[0].prn'", "PRN 40")
    assert "1-3, 5-32" in line  # the PRNs the packaged GPS almanac has
    toml = LIGHT + '[[faults]]\nkind = "gnss_wave"\nsystem = "GLONASS"\nprn = 30\nstart_s = 1.0\n'
    fly_refused(capsys, tmp_path, toml, "key 'faults[0].prn'", "slots 1-24")


# --- almanacs: parsed before any work, validity against the flight ------------------------------------


def _almanac_cases():
    agl = DATA.joinpath("glonass_MCCJ_180913.agl").read_text()
    agp = DATA.joinpath("gps_MCCJ_180913.agp").read_text()
    glo_yuma = "".join(
        f"******** GLONASS almanac for slot {k:02d} ********\nID: {k:02d}\nFrequency channel: 1\nHealth: 1\n"
        "Time of ascending node(s): 9552.06\nEccentricity: 0.0004\n\n" for k in (1, 2))
    return {
        "truncated.agl": ("\n".join(agl.splitlines()[:20]) + "\n0.95\n", "line 21"),
        "empty.agl": ("", "no satellite records"),
        "binary.agl": (bytes(range(256)) * 4, "not an ASCII almanac"),
        "corrupt.agp": (agp.replace("0.", "x.", 3), "line 2"),
        "nan.agp": (agp.replace("0.509", "nan", 1) if "0.509" in agp else agp.replace("0.", "nan", 1), "line"),
        "glonass_yuma.alm": (glo_yuma, "GLONASS almanacs are read in the IAC .agl format"),
    }


@pytest.mark.parametrize("name", sorted(_almanac_cases()))
def test_bad_almanac_refused_before_any_work(capsys, tmp_path, name):
    content, words = _almanac_cases()[name]
    p = tmp_path / name
    p.write_bytes(content if isinstance(content, bytes) else content.encode())
    fly_refused(capsys, tmp_path, _sub(LIGHT, "[gnss]\n", f'[gnss]\nalmanac = "{p}"\n'),
                "key 'gnss.almanac'", str(p), words)


@pytest.mark.parametrize("start, words", [
    ("1975-01-01T00:00:00Z", "before the GPS epoch"),
    ("2030-01-01T00:00:00Z", "days after the epoch of the GPS almanac"),
])
def test_start_time_the_almanacs_cannot_serve(capsys, tmp_path, start, words):
    toml = _sub(LIGHT, "start_time_utc = 2018-09-13T08:00:00Z", f"start_time_utc = {start}")
    fly_refused(capsys, tmp_path, toml, "key 'route.start_time_utc'", words)


def test_old_almanac_warns_and_flies(tmp_path, caplog):
    # 475 days between the 2020 YUMA almanac and the 2018 start: a warning, not an error (limit 730)
    from oins.scenarios.preflight import MAX_ALMANAC_SPAN_DAYS, check_gnss
    from oins.scenarios.schema import parse_scenario_text

    yuma = DATA.joinpath("yuma_gps_week2086_2020-01-01_maast.alm")
    sc = parse_scenario_text(_sub(LIGHT, "[gnss]\n", f'[gnss]\nalmanac = "{yuma}"\n'), "old.toml")
    assert MAX_ALMANAC_SPAN_DAYS > 475
    assert check_gnss(sc)["GPS"].format == "yuma"


# --- DEMs: read before any work, under the route, in known units -------------------------------------------


def _dem_toml(path) -> str:
    return _sub(LIGHT, "[filter]", f'[terrain]\nsource = "dem"\ndem_path = "{path}"\n\n[radar_altimeter]\n\n[filter]')


def _asc(x0, y0, cs, rows=4, cols=4, h=1000):
    return (f"ncols {cols}\nnrows {rows}\nxllcorner {x0}\nyllcorner {y0}\ncellsize {cs}\n"
            + (" ".join([str(h)] * cols) + "\n") * rows)


DEM_CASES = {
    "corrupt.tif": (b"II*\x00" + bytes(range(200)), "cannot read GeoTIFF"),
    "empty.hgt": (b"", "SRTM file name"),
    "N45E045.hgt": (b"\x00\x01" * 1000, "2000 bytes is not a square grid"),
    "binary.asc": (bytes(range(256)) * 8, "not an ASCII grid"),
    "truncated.asc": (_asc(44.9, 44.9, 0.02, rows=10, cols=10)[:-40].encode(), "expected 10 values"),
    "dem.xyz": (b"1 2 3\n", "unknown DEM format '.xyz'"),
    "far.asc": (_asc(7.0, 46.0, 0.05).encode(), "does not pass over it"),
    "utm.asc": (_asc(500000, 4980000, 30).encode(), "[terrain] dem_crs"),
    "absurd.asc": (_asc(44.9, 44.9, 0.05, h=32767).encode(), "not a DEM in metres"),
}


@pytest.mark.parametrize("name", sorted(DEM_CASES))
def test_bad_dem_refused_before_any_work(capsys, tmp_path, name):
    content, words = DEM_CASES[name]
    p = tmp_path / name
    p.write_bytes(content)
    fly_refused(capsys, tmp_path, _dem_toml(p), "key 'terrain.dem_path'", str(p), words)


def test_projected_grid_flies_with_dem_crs(tmp_path):
    # the same UTM grid is read once [terrain] dem_crs names its CRS (UTM 38N: the demo's 45 deg E)
    import pyproj

    from oins.scenarios.preflight import check_terrain
    from oins.scenarios.schema import parse_scenario_text

    e, n = pyproj.Transformer.from_crs(4326, 32638, always_xy=True).transform(45.0, 45.0)
    p = tmp_path / "utm.asc"
    p.write_text(_asc(round(e) - 3000, round(n) - 3000, 300, rows=40, cols=40))
    sc = parse_scenario_text(_sub(_dem_toml(p), 'source = "dem"', 'source = "dem"\ndem_crs = "EPSG:32638"'), "u.toml")
    check_terrain(sc)  # covers the start of the route: accepted


# --- what would not fit in time or memory ----------------------------------------------------------


def test_microsecond_step_refused_with_the_estimate(capsys, tmp_path):
    line = fly_refused(capsys, tmp_path, _sub(LIGHT, "time_step_s = 0.01", "time_step_s = 0.000001"),
                       "key 'route.time_step_s'", "steps of 1e-06 s", "of memory", extra=())
    assert re.search(r"about [\d.]+ (GB|TB) of memory", line), line


def test_mesh_too_big_for_memory_refused(capsys, tmp_path):
    toml = _sub(DEMO, 'source = "procedural"', 'source = "procedural"\ntile_size_m = 20000.0\nmesh_spacing_m = 1.0')
    fly_refused(capsys, tmp_path, toml, "key 'terrain.mesh_spacing_m'", "20001^2 vertices", "of memory")


# --- command-line options and output paths ----------------------------------------------------------


@pytest.mark.parametrize("argv, words", [
    (["fly", "demo", "--duration", "inf"], "--duration: expected a finite number"),
    (["fly", "demo", "--duration", "nan"], "--duration: expected a finite number"),
    (["fly", "demo", "--truth-rate", "inf"], "--truth-rate: expected a finite number"),
    (["trajectory", "demo", "--duration", "-1"], "--duration"),
])
def test_bad_numbers_on_the_command_line(capsys, tmp_path, argv, words):
    out = tmp_path / "out"
    refused(capsys, [*argv, "--out", out], out, words)


def test_empty_out_writes_nothing_in_the_current_folder(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _run(["fly", "demo", "--out", "", "--duration", "2"]) == 2
    err = capsys.readouterr().err
    assert "--out: expected a path, got ''" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_out_that_is_a_file(capsys, tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("mine")
    assert _run(["fly", "demo", "--out", f, "--duration", "2"]) == 2
    assert "is a file, expected a folder" in capsys.readouterr().err
    assert f.read_text() == "mine"


def test_render_time_inf(capsys, tmp_path):
    out = tmp_path / "f.png"
    refused(capsys, ["render", "demo", "--time", "inf", "--out", out], out, "--time: expected a finite number")


@pytest.mark.parametrize("depth, words", [
    ("FOLDER", "expected a .npy file path"),
    ("/proc/x.npy", "cannot write into /proc"),
])
def test_render_depth_that_cannot_be_written_leaves_no_png(capsys, tmp_path, depth, words):
    out = tmp_path / "f.png"
    depth = depth.replace("FOLDER", str(tmp_path))
    refused(capsys, ["render", "demo", "--time", "10", "--out", out, "--depth", depth], out, "--depth", words)


def test_render_depth_into_an_existing_folder_named_npy(capsys, tmp_path):
    (tmp_path / "d.npy").mkdir()
    out = tmp_path / "f.png"
    refused(capsys, ["render", "demo", "--time", "10", "--out", out, "--depth", tmp_path / "d.npy"], out,
            "is a folder, expected a file path")


@pytest.mark.parametrize("width", ["100000", "20000"])
def test_render_width_beyond_the_limit(capsys, tmp_path, width):
    out = tmp_path / "f.png"
    refused(capsys, ["render", "demo", "--time", "10", "--out", out, "--width", width], out,
            "key 'camera.width_px'", "8192")


def test_canvas_beyond_the_gl_ceiling_refused_before_allocating():
    from oins.errors import InputError
    from oins.render.camera import PinholeCamera
    from oins.render.renderer import GL_SIZE_CEILING_PX, TileRenderer

    # the schema caps [camera] at 8192 px; a camera made in Python is checked by the renderer
    cam = PinholeCamera.from_fov(GL_SIZE_CEILING_PX + 1, 16, 64.0)
    with pytest.raises(InputError, match=f"above {GL_SIZE_CEILING_PX} px"):
        TileRenderer(cam)


# --- datasets and baselines ---------------------------------------------------------------------------


@pytest.mark.parametrize("damage, words", [
    ("poses_cut", "poses.csv"),
    ("poses_last_line", "poses.csv, line 3"),
    ("depth_half", "cannot read depth map"),
    ("json_binary", "dataset.json"),
])
def test_detectors_on_a_damaged_dataset(capsys, tmp_path, make_tiny_dataset, damage, words):
    root = tmp_path / "ds"
    make_tiny_dataset(root)
    poses = root / "mav0" / "cam0" / "poses.csv"
    if damage == "poses_cut":
        poses.write_text("\n".join(poses.read_text().splitlines()[:2]) + "\n")
    elif damage == "poses_last_line":
        poses.write_text(poses.read_text()[:-25])
    elif damage == "depth_half":
        d = root / "mav0" / "cam0" / "depth" / "2000.tiff"
        d.write_bytes(d.read_bytes()[: d.stat().st_size // 2])
    else:
        (root / "dataset.json").write_bytes(b"\x80\x81" + (root / "dataset.json").read_bytes())
    out = tmp_path / "report"
    refused(capsys, ["detectors", root, "--out", out, "--detectors", "harris"], out, words)


def test_regress_bad_override_and_baseline(capsys, tmp_path):
    b = tmp_path / "b.json"
    refused(capsys, ["regress", "record", "demo", "--baseline", b, "--set", "ratio=NaN"], b,
            "key 'vision.ratio'", "finite")
    refused(capsys, ["regress", "record", "demo", "--baseline", b, "--set", "max_per_cell=\"6\""], b,
            "key 'vision.max_per_cell'", "integer")
    b.write_bytes(b"\xff\xfe junk")
    assert _run(["regress", "check", "demo", "--baseline", b]) == 2
    err = capsys.readouterr().err
    assert str(b) in err and len(err.strip().splitlines()) == 1


# --- the run folder: manifest, signals, full disk ----------------------------------------------------


def test_user_file_changed_during_a_run_is_not_listed_nor_deleted(tmp_path):
    out = tmp_path / "U"
    out.mkdir()
    (out / "notes.txt").write_text("x\n")
    sc = tmp_path / "light.toml"
    sc.write_text(LIGHT)
    env = dict(os.environ, PYOPENGL_PLATFORM="osmesa")
    p = subprocess.Popen([sys.executable, "-m", "oins.cli", "fly", str(sc), "--out", str(out), "--duration", "20"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(out / "manifest.json", p)
    with open(out / "notes.txt", "a") as fh:  # the user edits a file while the run goes on
        fh.write("y\n")
    assert p.wait(timeout=300) == 0, p.stderr.read()
    files = json.loads((out / "metrics.json").read_text())["files"]
    assert "notes.txt" not in files and "truth.csv" in files
    assert main(["fly", str(sc), "--out", str(out), "--duration", "2"]) == 0
    assert (out / "notes.txt").read_text() == "x\ny\n"


def _wait_for(path: Path, proc, timeout_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() - t0 < timeout_s
        time.sleep(0.05)


def test_sigterm_leaves_a_manifest_saying_interrupted(tmp_path):
    out = tmp_path / "run"
    sc = tmp_path / "light.toml"
    sc.write_text(LIGHT)
    env = dict(os.environ, PYOPENGL_PLATFORM="osmesa")
    p = subprocess.Popen([sys.executable, "-m", "oins.cli", "fly", str(sc), "--out", str(out)],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(out / "manifest.json", p)
    p.send_signal(signal.SIGTERM)
    rc = p.wait(timeout=60)
    err = p.stderr.read()
    assert rc == 128 + signal.SIGTERM and "Traceback" not in err
    assert [ln for ln in err.splitlines() if ln.strip()] == ["oins: terminated (SIGTERM)"]
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "interrupted"
    assert set(m["files"]) <= {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    # a later run of another scenario into the folder removes the interrupted run's files
    other = tmp_path / "other.toml"
    other.write_text(LIGHT.split("\n[imu]")[0] + "\n")
    assert main(["fly", str(other), "--out", str(out), "--duration", "2"]) == 0
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert on_disk == set(json.loads((out / "metrics.json").read_text())["files"])
    assert {"truth.csv", "metrics.json", "manifest.json"} <= on_disk
    assert not [f for f in on_disk if f.startswith(("imu", "gnss", "baro", "free_inertial", "nav"))]


def test_disk_full_mid_run_names_the_file_and_leaves_nothing(tmp_path):
    """A write that fails (here the file-size limit, EFBIG; a full disk, ENOSPC, takes the same
    path) names the file and removes what the run wrote, and the folder it made."""
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    sc = tmp_path / "light.toml"
    sc.write_text(LIGHT)
    out = tmp_path / "new" / "run"
    r = subprocess.run([sys.executable, "-m", "oins.cli", "fly", str(sc), "--out", str(out), "--duration", "20"],
                       preexec_fn=limit, capture_output=True, text=True, env=dict(os.environ, PYOPENGL_PLATFORM="osmesa"))
    # progress lines (a stage slower than 1 s on a loaded machine logs a few) are not the error
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("INFO oins.progress:")]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert re.search(rf"{re.escape(str(out))}/\w+\.\w+: File too large", lines[0]), lines[0]
    assert not (tmp_path / "new").exists()


def test_not_enough_free_space_refused_before_any_work(capsys, tmp_path):
    import shutil

    from oins.errors import InputError
    from oins.io import check_output

    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(InputError, match="MB free on the file system"):
        check_output(tmp_path / "out", "--out", "folder", need_bytes=2.0 * free)
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == []
