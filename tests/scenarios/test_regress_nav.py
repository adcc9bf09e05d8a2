"""`oins regress` scores the navigation too: seed-to-seed tolerances (oins.scenarios.regress)."""

from __future__ import annotations

import json
import math

import pytest

from oins.cli import main
from oins.scenarios import regress as nav

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

DUR = "3"  # 7 frames at 2 Hz, 3 GNSS epochs: the filter with camera rows from the first second


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    path = tmp_path_factory.mktemp("regress_nav") / "demo.json"
    assert main(["regress", "record", "demo", "--baseline", str(path), "--duration", DUR,
                 "--nav-seeds", "0,1"]) == 0  # two seeds keep it short (each check flies them again)
    return path


def test_record_stores_per_seed_values_and_their_spread(baseline):
    data = json.loads(baseline.read_text())
    n = data["navigation"]
    assert n["seeds"] == [0, 1] and n["duration_s"] == float(DUR) and n["k_sigma"] == nav.K_SIGMA
    assert all(c > 0 for c in n["camera_rows_used"])  # the camera rows took part in every run
    for name in nav.NAV_SCORES:
        s = n["scores"][name]
        assert len(s["values"]) == 2 and all(v is not None for v in s["values"])
        assert math.isclose(s["mean"], sum(s["values"]) / 2, rel_tol=1e-12)
        assert s["std"] > 0  # seeds differ: the tolerance is not zero


def test_unchanged_check_holds(baseline, capsys):
    capsys.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(baseline)]) == 0
    out = capsys.readouterr().out
    assert "nav.horizontal_rms_m" in out and "REGRESSED" not in out


def test_a_filter_without_gnss_fails_the_navigation_and_names_the_scores(baseline, capsys):
    capsys.readouterr()
    code = main(["regress", "check", "demo", "--baseline", str(baseline), "--set", "filter.pseudorange=false",
                 "--set", "filter.pseudorange_rate=false"])
    err = capsys.readouterr().err
    assert code == 1, err
    regressed = err.strip().splitlines()[-1]
    assert regressed.startswith("regressed:") and "nav.horizontal_rms_m" in regressed
    assert "mean_tracks" not in regressed  # the front end is the same


def test_compare_uses_the_spread_of_a_mean_of_n_seeds():
    base = {"seeds": [0, 1, 2, 3], "k_sigma": 3.0,
            "scores": {k: {"mean": 10.0, "std": 2.0} for k in nav.NAV_SCORES}}
    slack = 3.0 * 2.0 * math.sqrt(2.0 / 4)  # 4.243
    ok = {c.name: c.ok for c in nav.compare(base, {k: [14.2] * 4 for k in nav.NAV_SCORES})}
    assert all(ok.values())
    bad = {c.name: c.ok for c in nav.compare(base, {k: [10.0 + slack + 0.01] * 4 for k in nav.NAV_SCORES})}
    assert not any(bad.values())
    # lower is better for errors; the NEES is checked on both sides
    low = {c.name: c.ok for c in nav.compare(base, {k: [10.0 - slack - 0.01] * 4 for k in nav.NAV_SCORES})}
    assert low.pop("nav.nees_mean") is False and all(low.values())
    missing = nav.compare(base, {k: [1.0, None, 1.0, 1.0] for k in nav.NAV_SCORES})
    assert not any(c.ok for c in missing)


def test_bad_navigation_section_is_refused(baseline, tmp_path, capsys):
    data = json.loads(baseline.read_text())
    data["navigation"]["scores"]["nees_mean"]["std"] = "wide"
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["regress", "check", "demo", "--baseline", str(p)]) == 2
    err = capsys.readouterr().err
    assert "navigation.scores.nees_mean" in err and len(err.strip().splitlines()) == 1
    assert main(["regress", "check", "demo", "--baseline", str(baseline), "--set", "filter.no_such=1"]) == 2
    assert "no_such" in capsys.readouterr().err
