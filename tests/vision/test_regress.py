"""`oins regress record/check` on demo, a deliberate degradation, and oins.testing with a user's front end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from oins.cli import main
from oins.testing import render_segment, score_frontend
from oins.vision import regress

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

DUR = "3"  # 7 frames at 2 Hz


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    path = tmp_path_factory.mktemp("regress") / "demo.json"
    # the front end only: the navigation half is tested in tests/scenarios/test_regress_nav.py
    assert main(["regress", "record", "demo", "--baseline", str(path), "--duration", DUR, "--nav-seeds", "none"]) == 0
    return path


def test_record_then_check_holds(baseline, capsys):
    data = json.loads(baseline.read_text())
    assert data["scenario"] == "demo" and set(data["scores"]) == set(regress.SCORES)
    assert data["scores"]["mean_tracks"] > 100
    capsys.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(baseline)]) == 0
    assert "all scores hold" in capsys.readouterr().out


def test_halving_the_corners_fails_and_names_the_score(baseline, capsys):
    capsys.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(baseline), "--set", "max_per_cell=6"]) == 1
    err = capsys.readouterr().err
    assert "REGRESSED" in err and "regressed: mean_tracks" in err


def test_bad_inputs_exit_2(tmp_path, baseline):
    assert main(["regress", "check", "demo", "--baseline", str(tmp_path / "missing.json")]) == 2
    assert main(["regress", "check", "demo", "--baseline", str(baseline), "--set", "harris_k=0.5"]) == 2
    (tmp_path / "bad.json").write_text("{")
    assert main(["regress", "check", "demo", "--baseline", str(tmp_path / "bad.json")]) == 2


def test_compare_directions_and_tolerances():
    base = {"mean_tracks": 200.0, "match_precision": 0.99, "median_track_err_px": 0.1, "mean_track_length": 5.0}
    ok = regress.compare(base, dict(base, mean_tracks=181.0, median_track_err_px=0.149))
    assert all(c.ok for c in ok)
    bad = {c.name: c.ok for c in regress.compare(base, dict(base, mean_tracks=179.0, median_track_err_px=0.16,
                                                             match_precision=None))}
    assert bad == {"mean_tracks": False, "match_precision": False, "median_track_err_px": False,
                   "mean_track_length": True}
    better = regress.compare(base, dict(base, mean_tracks=400.0, median_track_err_px=0.01))
    assert all(c.ok for c in better)


def test_score_a_users_callable_front_end():
    seg = render_segment("demo", duration_s=float(DUR))
    ours = score_frontend(seg)
    assert ours["match_precision"] >= 0.95

    # a "front end" that reports the same ID for a fixed pixel in every frame: on a moving view
    # those are not the same ground point, so its matches are wrong
    def frozen(image, t_s):
        return np.arange(4), np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 300.0], [500.0, 400.0]])

    theirs = score_frontend(seg, frontend=frozen)
    assert theirs["frames"] == ours["frames"] and theirs["mean_tracks"] == 4
    assert theirs["match_precision"] < 0.5


def _edit(baseline, tmp_path, fn):
    data = json.loads(baseline.read_text())
    fn(data)
    p = tmp_path / "edited.json"
    p.write_text(json.dumps(data))
    return p


@pytest.mark.parametrize("damage", [
    lambda d: d["scores"].pop("match_precision"),           # silently unchecked before
    lambda d: d["scores"].update(mean_tracks="lots"),        # traceback before
    lambda d: d.update(duration_s=-3),
    lambda d: d.update(overrides=[1]),
    lambda d: d.clear() or d.update(format=regress.FORMAT, scores=[]),
])
def test_corrupt_baseline_exits_2_with_one_line(tmp_path, baseline, capfd, damage):
    p = _edit(baseline, tmp_path, damage)
    capfd.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(p)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0], err


@pytest.mark.parametrize("content", [b"[]", b"\x9d\xff\x00binary"])
def test_baseline_not_an_object_or_not_text(tmp_path, capfd, content):
    p = tmp_path / "b.json"
    p.write_bytes(content)
    capfd.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(p)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0], err


@pytest.mark.parametrize("args", [["gnss-jamming"], ["demo", "--duration", "2"], ["demo", "--seed", "99"]])
def test_check_refuses_a_baseline_of_another_scenario_length_or_seed(baseline, capfd, args):
    # a demo baseline checked on another scenario passed; a shorter segment "regressed" track length
    capfd.readouterr()
    assert main(["regress", "check", args[0], "--baseline", str(baseline), *args[1:]]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "recorded" in err[0], err
