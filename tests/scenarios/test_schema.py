"""Scenario files: built-ins load, bad files give one clear message naming file and key."""

import math

import pytest

from oins.errors import ScenarioError
from oins.scenarios.schema import builtin_names, load_scenario

GOOD = """
name = "t"
[route]
ground_speed_kmh = 110.0
waypoints = [
    { lat_deg = 45.0, lon_deg = 45.0, h_m = 4000.0 },
    { lat_deg = 45.1, lon_deg = 45.1, h_m = 4000.0 },
]
"""


def test_builtins_load():
    names = builtin_names()
    assert {"demo", "seed-male"} <= set(names)
    sm = load_scenario("seed-male")
    wps = [(w.lat_deg, w.lon_deg, w.h_m) for w in sm.route.waypoints]
    assert wps == [(45, 45, 4000), (45.5, 45.5, 4000), (45, 46, 4000), (45.5, 46.5, 4000)]
    assert sm.route.speed_mps == pytest.approx(30.556, abs=1e-3)
    assert sm.route.ellipsoid == "PZ90.11" and sm.route.time_step_s == 0.01
    assert sm.route.max_bank_deg == 15 and sm.route.max_pitch_deg == 15
    spec = sm.route.spec()
    assert spec.max_bank_rad == pytest.approx(math.radians(15))
    assert sm.route.start_time_utc.tzinfo is not None


def test_good_file(tmp_path):
    p = tmp_path / "ok.toml"
    p.write_text(GOOD)
    sc = load_scenario(p)
    assert sc.name == "t" and sc.route.ellipsoid == "WGS84"


BAD = {
    "unknown_key": (GOOD.replace("[route]", "[route]\nbogus = 1"), "route.bogus", "unknown key"),
    "lat_91": (GOOD.replace("lat_deg = 45.1", "lat_deg = 91.0"), "route.waypoints[1].lat_deg", "less than or equal to 90"),
    "negative_speed": (GOOD.replace("110.0", "-5.0"), "route.ground_speed_kmh", "greater than 0"),
    "one_waypoint": (GOOD.replace("    { lat_deg = 45.1, lon_deg = 45.1, h_m = 4000.0 },\n", ""), "route.waypoints", "at least 2"),
    "malformed": (GOOD.replace("[route]", "[route"), None, "malformed TOML"),
    "no_speed": (GOOD.replace("ground_speed_kmh = 110.0\n", ""), "route", "exactly one of ground_speed"),
    "top_level_unknown": ("colour = 3\n" + GOOD, "colour", "unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_file_and_key(tmp_path, case):
    text, key, fragment = BAD[case]
    p = tmp_path / f"{case}.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg
    assert fragment in msg
    if key:
        assert f"'{key}'" in msg
    assert "\n" not in msg


def test_missing_file_lists_builtins():
    with pytest.raises(ScenarioError, match="not a built-in name.*seed-male"):
        load_scenario("no-such-scenario")


def test_builtin_name_not_shadowed_by_a_folder(tmp_path, monkeypatch):
    # `oins fly demo --out demo` twice: the output folder "demo" must not hide the built-in
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").mkdir()
    assert load_scenario("demo").name == "demo"


CROSS = {
    # found only by the stage before, after truth.csv (and more) had been written
    "imu_rate": (GOOD + "[imu]\nrate_hz = 33.3\n", "imu.rate_hz", "time_step_s"),
    "faults_without_gnss": (GOOD + "[[faults]]\nkind = \"gnss_step\"\nsystem = \"GPS\"\nprn = 5\nstart_s = 1.0\n"
                            "end_s = 2.0\nstep_m = 3.0\n", "faults", "[gnss]"),
    "missing_almanac": (GOOD + "[gnss]\nalmanac = \"no-such.alm\"\n", "gnss.almanac", "no such file"),
    "missing_dem": (GOOD + "[terrain]\nsource = \"dem\"\ndem_path = \"no-such.tif\"\n", "terrain.dem_path",
                    "no such file"),
    "vision_grid_zero": (GOOD + "[vision]\ngrid = [0, 6]\n", "vision.grid[0]", "greater than or equal to 1"),
}


@pytest.mark.parametrize("case", sorted(CROSS))
def test_cross_section_problems_found_at_load(tmp_path, case):
    text, key, fragment = CROSS[case]
    p = tmp_path / f"{case}.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg and f"'{key}'" in msg and fragment in msg and "\n" not in msg


def test_climb_steeper_than_max_pitch_is_rejected(tmp_path):
    # flown at max pitch until the leg ended: the waypoint's 9000 m were silently never reached
    p = tmp_path / "climb.toml"
    p.write_text(GOOD.replace("{ lat_deg = 45.0, lon_deg = 45.0, h_m = 4000.0 }",
                              "{ lat_deg = 45.0, lon_deg = 45.0, h_m = 1000.0 }")
                 .replace("{ lat_deg = 45.1, lon_deg = 45.1, h_m = 4000.0 }",
                          "{ lat_deg = 45.01, lon_deg = 45.0, h_m = 9000.0 }"))
    with pytest.raises(ScenarioError, match=r"'route'.*waypoints 0 -> 1.*max_pitch_deg"):
        load_scenario(p)


def test_routes_keep_clear_of_the_poles(tmp_path):
    p = tmp_path / "pole.toml"
    p.write_text(GOOD.replace("lat_deg = 45.0, lon_deg = 45.0", "lat_deg = 84.0, lon_deg = 0.0")
                 .replace("lat_deg = 45.1, lon_deg = 45.1", "lat_deg = 84.0, lon_deg = 180.0"))
    with pytest.raises(ScenarioError, match=r"key .route.: .*leg 0-1 reaches latitude 89\.\d+ deg.*singular at the poles"):
        load_scenario(p)


def test_unflyable_fly_by_turn_is_reported(tmp_path, caplog):
    from oins.scenarios.trajectory import build_legs

    p = tmp_path / "uturn.toml"
    p.write_text(GOOD.replace("    { lat_deg = 45.1, lon_deg = 45.1, h_m = 4000.0 },\n",
                              "    { lat_deg = 45.01, lon_deg = 45.0, h_m = 4000.0 },\n"
                              "    { lat_deg = 45.0, lon_deg = 45.0001, h_m = 4000.0 },\n"))
    with caplog.at_level("WARNING"):
        build_legs(load_scenario(p).route.spec())
    assert "waypoint 1" in caplog.text and "turn needs" in caplog.text
