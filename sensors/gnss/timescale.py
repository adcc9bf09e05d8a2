"""Time scales: UTC, GPS time (week, time of week), GLONASS (Moscow) time.

GPS time = UTC + leap seconds (18 s since 2017-01-01). GLONASS time = UTC + 3 h
(Moscow time, no leap offset). Times inside the GNSS model are ``float`` seconds of GPS
time since the GPS epoch (1980-01-06 00:00:00), called ``t_gps_s``.
"""

from __future__ import annotations

import datetime as dt

GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)
SECONDS_PER_WEEK = 604800.0
SECONDS_PER_DAY = 86400.0
#: GLONASS system time (Moscow time) minus UTC, s.
MOSCOW_MINUS_UTC_S = 3 * 3600.0

#: (UTC date from which it holds, GPS - UTC in s). IERS Bulletin C.
_LEAP_SECONDS = (
    (dt.datetime(1999, 1, 1, tzinfo=dt.timezone.utc), 13),
    (dt.datetime(2006, 1, 1, tzinfo=dt.timezone.utc), 14),
    (dt.datetime(2009, 1, 1, tzinfo=dt.timezone.utc), 15),
    (dt.datetime(2012, 7, 1, tzinfo=dt.timezone.utc), 16),
    (dt.datetime(2015, 7, 1, tzinfo=dt.timezone.utc), 17),
    (dt.datetime(2017, 1, 1, tzinfo=dt.timezone.utc), 18),
)


def _utc(t: dt.datetime) -> dt.datetime:
    return t.replace(tzinfo=dt.timezone.utc) if t.tzinfo is None else t.astimezone(dt.timezone.utc)


def gps_minus_utc_s(t_utc: dt.datetime) -> int:
    """Leap seconds GPS - UTC at ``t_utc`` (13 s before 1999 is not covered; returns 13)."""
    t_utc = _utc(t_utc)
    out = 13
    for start, n in _LEAP_SECONDS:
        if t_utc >= start:
            out = n
    return out


def utc_to_gps_seconds(t_utc: dt.datetime) -> float:
    """Seconds of GPS time since the GPS epoch for a UTC instant."""
    t_utc = _utc(t_utc)
    return (t_utc - GPS_EPOCH).total_seconds() + gps_minus_utc_s(t_utc)


def gps_seconds_to_week_tow(t_gps_s):
    """Split GPS seconds (scalar or array) into (full week number, time of week in s)."""
    import numpy as np

    t = np.asarray(t_gps_s, dtype=float)
    week = np.floor(t / SECONDS_PER_WEEK)
    return week.astype(int), t - week * SECONDS_PER_WEEK


def gps_week_of_date(day: dt.date | dt.datetime) -> int:
    """Full GPS week number containing ``day``."""
    if isinstance(day, dt.datetime):
        day = _utc(day).date()
    return (day - GPS_EPOCH.date()).days // 7


def resolve_week(week_mod_1024: int, reference: dt.date | dt.datetime) -> int:
    """Full GPS week from a 10-bit week number: the candidate nearest the reference date's week."""
    ref = gps_week_of_date(reference)
    k = round((ref - week_mod_1024) / 1024.0)
    return int(week_mod_1024 + 1024 * k)


def moscow_midnight_gps_seconds(day: dt.date) -> float:
    """GPS seconds of 00:00 Moscow time (GLONASS time) on calendar ``day``."""
    t_utc = dt.datetime(day.year, day.month, day.day, tzinfo=dt.timezone.utc) - dt.timedelta(seconds=MOSCOW_MINUS_UTC_S)
    return utc_to_gps_seconds(t_utc)
