"""``--set section.key=value`` overrides (oins.scenarios.schema.load_scenario(name, overrides)) and
``[route] duration_s``."""

import json

import pytest

from oins.cli import main
from oins.errors import ScenarioError
from oins.scenarios.schema import apply_overrides, load_scenario, parse_override


@pytest.mark.parametrize("text, path, value", [
    ("imu.grade=navigation", ["imu", "grade"], "navigation"),
    ("filter.pr_sigma_scale=3", ["filter", "pr_sigma_scale"], 3),
    ("route.time_step_s=0.02", ["route", "time_step_s"], 0.02),
    ("filter.baro=false", ["filter", "baro"], False),
    ("camera.boresight_error_deg=[0.1,0,0]", ["camera", "boresight_error_deg"], [0.1, 0, 0]),
    ('name="with spaces"', ["name"], "with spaces"),
    ("description=a plain text, not TOML", ["description"], "a plain text, not TOML"),
    ("faults.0.end_s=900", ["faults", "0", "end_s"], 900),
    ("terrain = { relief_m = 0 }", ["terrain"], {"relief_m": 0}),
])
def test_parse_override(text, path, value):
    p, v = parse_override(text)
    assert p == path and v == value and type(v) is type(value)


@pytest.mark.parametrize("text", ["imu.grade", "=3", "imu..grade=1", ".grade=1"])
def test_malformed_override(text):
    with pytest.raises(ScenarioError, match="expected section.key=value"):
        parse_override(text)


def test_apply_overrides_creates_sections_and_indexes_arrays():
    data = {"route": {"time_step_s": 0.01}, "faults": [{"kind": "gnss_step", "start_s": 1.0}]}
    touched = apply_overrides(data, ["filter.baro=false", "route.time_step_s=0.02", "faults.0.start_s=5",
                                     "route.time_step_s=0.05"])
    assert data == {"route": {"time_step_s": 0.05}, "faults": [{"kind": "gnss_step", "start_s": 5}],
                    "filter": {"baro": False}}  # the last of two wins
    assert touched == {"filter.baro": "filter.baro=false", "route.time_step_s": "route.time_step_s=0.05",
                       "faults[0].start_s": "faults.0.start_s=5"}
    for bad, msg in [("route.time_step_s.x=1", "is a value, not a table"),
                     ("faults.3.start_s=1", "has 1 entries"), ("faults.kind=x", "index it with an integer")]:
        with pytest.raises(ScenarioError, match=msg):
            apply_overrides(data, [bad], "f.toml")


def test_load_scenario_with_overrides():
    base = load_scenario("seed-male")
    sc = load_scenario("seed-male", ["imu.grade=navigation", "filter.pr_sigma_scale=3",
                                     "camera.boresight_error_deg=[0.1,0,0]", "seed=9"])
    assert base.imu.grade == "tactical" and sc.imu.grade == "navigation"
    assert sc.filter.pr_sigma_scale == 3.0 and sc.camera.boresight_error_deg == [0.1, 0.0, 0.0] and sc.seed == 9
    assert sc.gnss == base.gnss and sc.route == base.route  # nothing else moves
    jam = load_scenario("gnss-jamming", ["filter.baro=false", "imu.grade=mems"])  # no [filter], no [imu] there
    assert jam.filter is not None and jam.filter.baro is False and jam.imu.grade == "mems"


@pytest.mark.parametrize("text, names", [
    ("imu.grade=navy", ["--set imu.grade=navy", "key 'imu.grade'", "'navy'"]),
    ("imu.gradee=mems", ["--set imu.gradee=mems", "unknown key"]),
    ("route.time_step_s=-1", ["--set route.time_step_s=-1", "greater than 0"]),
    ("imu.rate_hz=33", ["--set imu.rate_hz=33", "1 / (route.time_step_s * integer)"]),
    ("faults.0.end_s=1", ["--set faults.0.end_s=1", "end_s must be after start_s"]),
])
def test_bad_override_names_the_set_option(text, names):
    with pytest.raises(ScenarioError) as e:
        load_scenario("gnss-jamming" if text.startswith("faults") else "demo", [text])
    msg = str(e.value)
    assert "\n" not in msg and all(n in msg for n in names), msg


def test_fly_with_overrides_through_the_cli(tmp_path, capsys):
    out = tmp_path / "run"
    # gnss-jamming has neither [imu] nor [filter]: both appear
    assert main(["fly", "gnss-jamming", "--out", str(out), "--duration", "4", "--set", "imu.grade=navigation",
                 "--set", "filter.baro=false", "--set", "filter.pr_sigma_scale=3"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["overrides"] == ["imu.grade=navigation", "filter.baro=false", "filter.pr_sigma_scale=3"]
    assert "filter" in m and "free_inertial" in m and (out / "nav.csv").exists()
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["fly", "demo", "--out", str(bad), "--set", "imu.grade=navy"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "--set imu.grade=navy" in err[0] and "built-in scenario 'demo'" in err[0]
    assert not bad.exists()  # refused before any work
    assert main(["fly", "demo", "--out", str(bad), "--set", "imu.grade"]) == 2
    assert "expected section.key=value" in capsys.readouterr().err and not bad.exists()


def test_trajectory_and_render_take_overrides(tmp_path, capsys):
    from oins import io

    out = tmp_path / "t.csv"
    assert main(["trajectory", "demo", "--out", str(out), "--rate", "1", "--duration", "20",
                 "--set", "route.ground_speed_kmh=72"]) == 0
    _, d = io.read_csv(out)
    assert abs(d[-1, 4] ** 2 + d[-1, 5] ** 2 - 20.0 ** 2) < 1e-6  # 72 km/h = 20 m/s
    assert main(["render", "demo", "--time", "1", "--out", str(tmp_path / "f.png"),
                 "--set", "camera.width_px=9"]) == 2
    assert "--set camera.width_px=9" in capsys.readouterr().err


def test_route_duration(tmp_path):
    from oins.scenarios.trajectory import generate

    sc = load_scenario("demo", ["route.duration_s=30"])
    assert sc.route.duration_s == 30.0 and load_scenario("demo").route.duration_s is None
    assert sc.route.run_duration_s() == 30.0 and sc.route.run_duration_s(10.0) == 10.0
    assert sc.route.run_duration_s(100.0) == 30.0  # --duration shortens, never lengthens
    spec = sc.route.spec()
    assert spec.duration_s == 30.0
    assert generate(spec).t_s[-1] == pytest.approx(30.0) and generate(spec, duration_s=100.0).t_s[-1] == pytest.approx(30.0)
    for bad in ("route.duration_s=0", "route.duration_s=-5", "route.duration_s=soon"):
        with pytest.raises(ScenarioError, match="route.duration_s"):
            load_scenario("demo", [bad])
    out = tmp_path / "run"
    assert main(["fly", "gnss-jamming", "--out", str(out), "--set", "route.duration_s=3", "--duration", "50"]) == 0
    assert json.loads((out / "metrics.json").read_text())["duration_s"] == pytest.approx(3.0)
