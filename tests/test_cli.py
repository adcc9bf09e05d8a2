"""The command line: exit codes, outputs, clean errors without tracebacks."""

import json
import subprocess
import sys

import numpy as np
import pytest

from oins import io
from oins.cli import main
from oins.scenarios.trajectory import TRUTH_COLUMNS


def test_version_and_scenarios(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert "oins" in capsys.readouterr().out
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "seed-male" in out and "demo" in out


def test_trajectory_command(tmp_path):
    out = tmp_path / "truth.csv"
    assert main(["trajectory", "demo", "--out", str(out), "--rate", "1", "--duration", "20"]) == 0
    cols, data = io.read_csv(out)
    assert tuple(cols) == TRUTH_COLUMNS
    assert data.shape == (21, len(TRUTH_COLUMNS))
    assert np.allclose(np.diff(data[:, 0]), 1.0)


def test_fly_writes_truth_and_metrics(tmp_path):
    out = tmp_path / "run"
    assert main(["fly", "demo", "--out", str(out), "--duration", "10", "--seed", "3"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "demo" and m["seed"] == 3
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["distance_m"] == pytest.approx(10.0 * 110 / 3.6, rel=1e-6)
    assert m["timing"]["wall_s"] > 0 and m["timing"]["realtime_factor"] > 0
    assert (out / "truth.csv").exists()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_same_seed_same_outputs(tmp_path):
    for d in ("a", "b"):
        assert main(["fly", "demo", "--out", str(tmp_path / d), "--duration", "5"]) == 0
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    for f in files:
        if f.name not in ("metrics.json", "manifest.json"):  # wall times; file modification times
            assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    ma = json.loads((tmp_path / "a" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "b" / "metrics.json").read_text())
    ma.pop("timing"), mb.pop("timing")
    assert ma == mb


BAD_FILES = {
    "unknown_key": "name='x'\n[route]\nground_speed_kmh=1\nfoo=2\nwaypoints=[{lat_deg=1,lon_deg=1,h_m=0},{lat_deg=2,lon_deg=1,h_m=0}]\n",
    "lat_91": "name='x'\n[route]\nground_speed_kmh=1\nwaypoints=[{lat_deg=91,lon_deg=1,h_m=0},{lat_deg=2,lon_deg=1,h_m=0}]\n",
    "negative_speed": "name='x'\n[route]\nground_speed_kmh=-1\nwaypoints=[{lat_deg=1,lon_deg=1,h_m=0},{lat_deg=2,lon_deg=1,h_m=0}]\n",
    "one_waypoint": "name='x'\n[route]\nground_speed_kmh=1\nwaypoints=[{lat_deg=1,lon_deg=1,h_m=0}]\n",
    "malformed": "name='x'\n[route\n",
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_scenario_exit_2_one_line(tmp_path, case):
    p = tmp_path / f"{case}.toml"
    p.write_text(BAD_FILES[case])
    r = subprocess.run([sys.executable, "-m", "oins.cli", "fly", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(p) in lines[0]


def test_bad_option_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fly", "demo", "--out", "x", "--duration", "-3"])
    assert e.value.code == 2


def test_failed_rerun_leaves_the_previous_run_alone(tmp_path):
    # a rerun refused on its input writes nothing and deletes nothing: the previous run's files
    # stay as they were, a consistent set (the refusal happens before any work)
    route = ("name = \"t\"\n[route]\nground_speed_kmh = 110.0\nwaypoints = [\n"
             "  { lat_deg = 45.0, lon_deg = 45.0, h_m = 4000.0 },\n  { lat_deg = 45.1, lon_deg = 45.1, h_m = 4000.0 },\n]\n")
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(route)
    (tmp_path / "junk.alm").write_text("not an almanac\n")
    bad.write_text(route + f"[gnss]\nalmanac = \"{tmp_path / 'junk.alm'}\"\n")
    out = tmp_path / "run"
    assert main(["fly", str(good), "--out", str(out), "--duration", "2"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["fly", str(bad), "--out", str(out), "--duration", "2"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_rerun_into_the_same_folder_leaves_no_stale_files(tmp_path):
    out = tmp_path / "run"
    assert main(["fly", "demo", "--out", str(out), "--duration", "2"]) == 0
    first = json.loads((out / "metrics.json").read_text())["files"]
    assert {"truth.csv", "imu.parquet", "features.parquet", "metrics.json", "report.html"} <= set(first)
    (out / "notes.txt").write_text("mine")  # not written by oins: must survive
    assert main(["fly", "gnss-jamming", "--out", str(out), "--duration", "2"]) == 0
    second = json.loads((out / "metrics.json").read_text())["files"]
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert on_disk == set(second) | {"notes.txt"}
    assert "features.parquet" not in on_disk and not (out / "frames").exists()


@pytest.mark.parametrize("rate", ["3", "1000"])
def test_output_rate_must_divide_the_truth_rate(tmp_path, capsys, rate):
    assert main(["trajectory", "demo", "--out", str(tmp_path / "t.csv"), "--rate", rate, "--duration", "2"]) == 2
    assert main(["fly", "demo", "--out", str(tmp_path / "f"), "--truth-rate", rate, "--duration", "2"]) == 2
    err = capsys.readouterr().err
    assert "divided by an integer" in err and "Traceback" not in err
    assert not (tmp_path / "t.csv").exists() and not (tmp_path / "f" / "truth.csv").exists()


def test_a_shorter_run_is_the_start_of_a_longer_one(tmp_path):
    """Every random sequence has its own stream, so --duration does not change what came before."""
    for d in ("4", "8"):
        assert main(["fly", "demo", "--out", str(tmp_path / d), "--duration", d]) == 0
    files = sorted(p.name for p in (tmp_path / "4").glob("*.csv"))
    assert {"nav.csv"} <= set(files)
    series = [f for f in files if "t_s" in (tmp_path / "4" / f).read_text().splitlines()[0].split(",")]
    # landmarks.csv is one row per landmark, with the filter's covariance at its drop or at the
    # end of the run: not a time series, so not a prefix of the longer run's
    assert set(files) - set(series) <= {"landmarks.csv"}
    for name in series:
        rows = []
        for d in ("4", "8"):
            lines = (tmp_path / d / name).read_text().splitlines()
            t = lines[0].split(",").index("t_s")
            rows.append([ln for ln in lines[1:] if float(ln.split(",")[t]) <= 3.0])
        assert rows[0] == rows[1], name
    logs = sorted(p.name for p in (tmp_path / "4").glob("*.parquet"))
    assert {"imu.parquet", "gnss.parquet", "baro.parquet", "radalt.parquet", "features.parquet"} <= set(logs)
    for name in logs:
        rows = []
        for d in ("4", "8"):
            cols, data = io.read_table(tmp_path / d / name)
            rows.append(data[data[:, cols.index("t_s")] <= 3.0])
        assert np.array_equal(rows[0], rows[1], equal_nan=True), name
