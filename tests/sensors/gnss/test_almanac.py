"""Almanac parsers: the four shipped samples, week rollover, malformed files."""

import datetime as dt
import math

import pytest

from oins.errors import DataFormatError
from oins.sensors.gnss import almanac, timescale

YUMA = "yuma_gps_week2086_2020-01-01_maast.alm"
SEM = "sem_gps_week387_gpstk.al3"
AGP = "gps_MCCJ_180913.agp"
AGL = "glonass_MCCJ_180913.agl"


@pytest.mark.parametrize("name, system, fmt, count", [
    (YUMA, "GPS", "yuma", 31), (SEM, "GPS", "sem", 30), (AGP, "GPS", "agp", 31), (AGL, "GLONASS", "agl", 24),
])
def test_samples_parse(name, system, fmt, count):
    alm = almanac.load_almanac(almanac.data_path(name), dt.date(2020, 1, 1))
    assert (alm.system, alm.format, len(alm)) == (system, fmt, count)
    ids = [r.id for r in alm.records]
    assert ids == sorted(ids) and len(set(ids)) == count


def test_yuma_values_and_week_rollover():
    alm = almanac.parse_yuma(almanac.data_path(YUMA), reference=dt.date(2020, 1, 1))
    r = alm.records[0]
    assert r.prn == 1 and r.healthy
    assert r.ecc == pytest.approx(0.9250164032e-2)
    assert r.sqrt_a_m05 == pytest.approx(5153.594238)
    assert r.i0_rad == pytest.approx(0.9785563052)
    assert r.week == 2086  # 38 + 2 * 1024
    assert almanac.parse_yuma(almanac.data_path(YUMA), reference=dt.date(2000, 1, 1)).records[0].week == 1062
    assert timescale.resolve_week(38, dt.date(2019, 12, 1)) == 2086
    assert timescale.resolve_week(1023, dt.date(2019, 4, 10)) == 2047  # just after the 2019 rollover


def test_sem_units_and_week():
    alm = almanac.parse_sem(almanac.data_path(SEM), reference=dt.date(2007, 6, 1))
    r = alm.records[0]
    assert r.week == 1411 and r.toa_s == 589824.0
    # inclination is an offset from 0.30 semicircles, angles in semicircles
    assert r.i0_rad == pytest.approx((0.30 + 0.14945983886719e-1) * math.pi)
    assert r.omega0_rad == pytest.approx(-0.57885289192200 * math.pi)
    assert r.af0_s == pytest.approx(0.10395050048828e-3)
    unhealthy = [x.prn for x in alm.records if not x.healthy]
    assert 4 in unhealthy  # health 63 in the file


def test_agp_epoch_matches_its_date():
    r = almanac.parse_agp(almanac.data_path(AGP)).records[0]
    # toa 589824 s of week 2018 = Saturday 15 Sep 2018 19:50:24 GPS time, as the record's date says
    t = timescale.GPS_EPOCH + dt.timedelta(seconds=r.t_oa_gps_s)
    assert t.replace(tzinfo=None) == dt.datetime(2018, 9, 15, 19, 50, 24)
    assert math.degrees(r.i0_rad) == pytest.approx(55.70, abs=0.05)


def test_agl_fields():
    alm = almanac.parse_agl(almanac.data_path(AGL))
    r = alm.records[0]
    assert (r.slot, r.channel, r.healthy, r.day) == (1, 1, True, dt.date(2018, 9, 13))
    assert r.t_lambda_s == 9552.0625
    assert r.lambda_rad == pytest.approx(-0.9923382 * math.pi)
    assert r.delta_t_s == pytest.approx(-2656.180)
    chans = [x.channel for x in alm.records]
    assert all(-7 <= k <= 6 for k in chans)
    assert max(chans.count(k) for k in chans) <= 2  # antipodal slots share a channel
    # node epoch: 13 Sep 2018 00:00 Moscow = 12 Sep 21:00 UTC; + 18 leap seconds in GPS time
    t = timescale.GPS_EPOCH + dt.timedelta(seconds=r.node_epoch_gps_s - 18)
    assert t == dt.datetime(2018, 9, 12, 21, 0, tzinfo=dt.timezone.utc) + dt.timedelta(seconds=9552.0625)


def _corrupt(tmp_path, name, lineno, new_text):
    lines = almanac.data_path(name).read_text().splitlines()
    lines[lineno - 1] = new_text
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


@pytest.mark.parametrize("name, lineno, text, message", [
    (YUMA, 4, "Eccentricity:               abc", "not a number"),
    (YUMA, 8, "SQRT(A)  (m 1/2):           9999.0", "SQRT(A)"),
    (SEM, 8, " 0.67005157470703E-0002  0.14945983886719E-0001", "expected 3 numbers"),
    (AGP, 2, " 1     0   2018  589824   15 09 2018  71424.000 -0.88691711E-04 x -0.24774636E-08", "not a number"),
    (AGL, 3, "-0.9923382E+00  0.6754875E-02 -0.2874756E-01  0.4005432E-03", "expected 6 numbers"),
])
def test_malformed_names_file_and_line(tmp_path, name, lineno, text, message):
    p = _corrupt(tmp_path, name, lineno, text)
    with pytest.raises(DataFormatError) as exc:
        almanac.load_almanac(p, dt.date(2020, 1, 1))
    assert exc.value.line == lineno
    assert str(p) in str(exc.value) and f"line {lineno}" in str(exc.value) and message in str(exc.value)


def test_truncated_and_unknown(tmp_path):
    p = tmp_path / "short.agl"
    p.write_text("\n".join(almanac.data_path(AGL).read_text().splitlines()[:4]) + "\n")
    with pytest.raises(DataFormatError, match="multiple of 3"):
        almanac.load_almanac(p)
    q = tmp_path / "what.alm"
    q.write_text("hello\n")
    with pytest.raises(DataFormatError, match="what.alm"):
        almanac.load_almanac(q)
    with pytest.raises(DataFormatError, match="cannot read"):
        almanac.load_almanac(tmp_path / "missing.agp")


def test_user_almanac_replaces_its_system_only():
    alms = almanac.load_almanacs([almanac.data_path(YUMA)], reference=dt.date(2020, 1, 1))
    assert alms["GPS"].format == "yuma" and alms["GLONASS"].format == "agl"
    default = almanac.default_almanacs()
    assert default["GPS"].format == "agp" and default["GLONASS"].format == "agl"


def test_scenario_key_takes_user_almanac(tmp_path):
    from oins.scenarios.schema import parse_scenario

    sc = parse_scenario({
        "name": "x", "route": {"ground_speed_kmh": 100.0, "waypoints": [
            {"lat_deg": 45.0, "lon_deg": 45.0, "h_m": 4000.0}, {"lat_deg": 45.1, "lon_deg": 45.0, "h_m": 4000.0}]},
        "gnss": {"almanac": str(almanac.data_path(YUMA))},
    })
    assert sc.gnss.almanac_paths() == [str(almanac.data_path(YUMA))]
