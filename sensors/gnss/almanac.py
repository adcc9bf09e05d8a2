"""Almanac parsers: YUMA and SEM (GPS), and the IAC native ``.agp`` (GPS) / ``.agl`` (GLONASS).

Every parser returns an :class:`Almanac` (one system, one record per satellite) with
angles in radians, times in seconds and epochs as GPS seconds since 1980-01-06
(:mod:`oins.sensors.gnss.timescale`). A malformed file raises
:class:`oins.errors.DataFormatError` naming the file and the line.

Formats
-------
YUMA (US Coast Guard): ``key: value`` blocks; angles in rad, rates in rad/s, absolute
inclination; 10-bit week (mod 1024).

SEM (US Coast Guard): header ``N name`` / ``week toa``; per satellite PRN, SVN, URA,
``e  delta_i  OmegaDot`` / ``sqrtA  Omega0  omega`` / ``M0  af0  af1``, health, config.
Angles in semicircles; inclination as an offset from 0.30 semicircles; 10-bit week.

IAC ``.agp`` (Information-Analytical Centre, Roscosmos), 3 lines per satellite:
``dd mm yyyy code`` / ``PRN health week toa dd mm yyyy t_oa af0 af1 OmegaDot`` /
``Omega0 i omega e sqrtA M0``; angles in semicircles, absolute inclination, full week.

IAC ``.agl``, 3 lines per slot: ``dd mm yyyy code`` / ``slot channel health dd mm yyyy
t_lambda tau_c tau_gps tau_n`` / ``lambda delta_i omega epsilon delta_T delta_T_dot``;
``lambda, delta_i, omega`` in semicircles, ``t_lambda`` in seconds of Moscow time of that
date, ``delta_T`` in s/rev, ``delta_T_dot`` in s/rev^2, health 1 = healthy (ICD GLONASS
5.1, section 4.5, almanac parameters).
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Sequence

from oins.errors import DataFormatError
from oins.sensors.gnss import timescale

SEMICIRCLE_TO_RAD = math.pi
#: SEM inclination reference, semicircles (IS-GPS-200 table 20-VI: i0 = 0.30 semicircles).
SEM_I_REF_SC = 0.30

GPS = "GPS"
GLONASS = "GLONASS"


@dataclass(frozen=True)
class GpsAlmanacRecord:
    """One GPS satellite's almanac (IS-GPS-200 table 20-VI quantities, SI units)."""

    prn: int
    healthy: bool
    ecc: float
    week: int  #: full GPS week of the reference time
    toa_s: float  #: reference time of week, s
    i0_rad: float
    omega_dot_radps: float
    sqrt_a_m05: float
    omega0_rad: float  #: longitude of the ascending node at the start of ``week``
    w_rad: float  #: argument of perigee
    m0_rad: float
    af0_s: float
    af1_sps: float

    @property
    def t_oa_gps_s(self) -> float:
        """Reference epoch of the almanac, GPS seconds since 1980-01-06."""
        return self.week * timescale.SECONDS_PER_WEEK + self.toa_s

    @property
    def id(self) -> int:
        return self.prn


@dataclass(frozen=True)
class GlonassAlmanacRecord:
    """One GLONASS slot's almanac (ICD GLONASS 5.1 section 4.5 quantities, SI units)."""

    slot: int
    channel: int  #: frequency channel number k (-7..+6)
    healthy: bool
    day: dt.date  #: calendar day (Moscow time) of ``t_lambda_s``
    t_lambda_s: float  #: time of the first ascending node of that day, s of Moscow time
    lambda_rad: float  #: longitude (PZ-90) of that ascending node
    delta_i_rad: float  #: inclination correction to 63 deg
    w_rad: float  #: argument of perigee at t_lambda
    ecc: float
    delta_t_s: float  #: draconic period correction to 43200 s, s/rev
    delta_t_dot: float  #: its rate, s/rev^2
    tau_n_s: float  #: coarse satellite clock offset from GLONASS time, s (t_sys = t_sv + tau_n)

    @property
    def node_epoch_gps_s(self) -> float:
        """The ascending-node epoch as GPS seconds since 1980-01-06."""
        return timescale.moscow_midnight_gps_seconds(self.day) + self.t_lambda_s

    @property
    def id(self) -> int:
        return self.slot


@dataclass(frozen=True)
class Almanac:
    """Almanac of one system: ``records`` sorted by PRN / slot."""

    system: str  #: ``"GPS"`` or ``"GLONASS"``
    records: tuple
    source: str
    format: str  #: ``"yuma"``, ``"sem"``, ``"agp"``, ``"agl"``

    def __len__(self) -> int:
        return len(self.records)

    def healthy(self) -> tuple:
        return tuple(r for r in self.records if r.healthy)


# --- helpers ---------------------------------------------------------------------------


def _floats(path, lineno: int, text: str, n: int, what: str) -> list[float]:
    parts = text.split()
    if len(parts) != n:
        raise DataFormatError(path, lineno, f"expected {n} numbers ({what}), found {len(parts)}: {text.strip()!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise DataFormatError(path, lineno, f"not a number in {what}: {text.strip()!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise DataFormatError(path, lineno, f"NaN or infinity in {what}: {text.strip()!r}")
    return vals


def _int(path, lineno: int, text: str, what: str) -> int:
    try:
        v = float(text)
    except ValueError:
        raise DataFormatError(path, lineno, f"expected an integer {what}, found {text.strip()!r}") from None
    if not math.isfinite(v) or v != int(v):
        raise DataFormatError(path, lineno, f"expected an integer {what}, found {text.strip()!r}")
    return int(v)


def _date(path, lineno: int, d: float, m: float, y: float) -> dt.date:
    try:
        return dt.date(int(y), int(m), int(d))
    except (ValueError, OverflowError):
        raise DataFormatError(path, lineno, f"invalid date {d:g}.{m:g}.{y:g}") from None


def _check_range(path, lineno, name, value, lo, hi):
    if not (lo <= value <= hi):
        raise DataFormatError(path, lineno, f"{name} = {value!r} outside [{lo}, {hi}]")


def _week(week: int, reference) -> int:
    if week >= 1024:
        return week
    if reference is None:
        # the rollover era that started on 2019-04-07 (weeks 2048..3071)
        return week + 2048
    return timescale.resolve_week(week, reference)


def _read(path) -> list[str]:
    try:
        text = Path(path).read_text(encoding="ascii", errors="strict")
    except UnicodeDecodeError as exc:
        raise DataFormatError(path, None, f"not an ASCII almanac file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise DataFormatError(path, None, f"cannot read: {exc.strerror}") from None
    return text.splitlines()


def epoch_gps_s(alm: "Almanac") -> float:
    """A representative epoch of the almanac (median reference epoch of its records), GPS seconds."""
    import statistics

    return statistics.median(r.t_oa_gps_s if alm.system == GPS else r.node_epoch_gps_s for r in alm.records)


def _finish(system, records, path, fmt) -> Almanac:
    if not records:
        raise DataFormatError(path, None, f"no satellite records found ({fmt} format)")
    ids = [r.id for r in records]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise DataFormatError(path, None, f"duplicate satellite ids {dup}")
    return Almanac(system, tuple(sorted(records, key=lambda r: r.id)), str(path), fmt)


# --- YUMA ------------------------------------------------------------------------------

_YUMA_KEYS = {
    "id": "prn", "health": "health", "eccentricity": "ecc", "time of applicability(s)": "toa",
    "orbital inclination(rad)": "i0", "rate of right ascen(r/s)": "omega_dot", "sqrt(a) (m 1/2)": "sqrt_a", "right ascen at week(rad)": "omega0", "argument of perigee(rad)": "w",
    "mean anom(rad)": "m0", "af0(s)": "af0", "af1(s/s)": "af1", "week": "week",
}
#: Words of a GLONASS almanac (slots, frequency channels, draconic period, Moscow time) in a key: value file.
_GLONASS_WORDS = re.compile(r"glonass|\bslot\b|frequency channel|draconic|\btau|lambda|moscow", re.IGNORECASE)
_YUMA_FIELDS = ("prn", "health", "ecc", "toa", "i0", "omega_dot", "sqrt_a", "omega0", "w", "m0", "af0", "af1", "week")


def parse_yuma(path, reference: dt.date | dt.datetime | None = None) -> Almanac:
    """Parse a YUMA almanac. ``reference`` resolves the 10-bit week (nearest week to that date)."""
    lines = _read(path)
    records = []
    block: dict[str, tuple[float, int]] | None = None
    start = 0

    def close(block, start):
        missing = [f for f in _YUMA_FIELDS if f not in block]
        if missing:
            raise DataFormatError(path, start, f"YUMA block lacks {', '.join(missing)}")
        v = {k: val for k, (val, _) in block.items()}
        _check_range(path, block["prn"][1], "ID (PRN)", v["prn"], 1, 63)
        _check_range(path, block["week"][1], "week", v["week"], 0, 9999)
        _check_range(path, block["ecc"][1], "eccentricity", v["ecc"], 0.0, 0.1)
        _check_range(path, block["sqrt_a"][1], "SQRT(A)", v["sqrt_a"], 4000.0, 6000.0)
        _check_range(path, block["toa"][1], "time of applicability", v["toa"], 0.0, timescale.SECONDS_PER_WEEK)
        records.append(GpsAlmanacRecord(
            prn=int(v["prn"]), healthy=int(v["health"]) == 0, ecc=v["ecc"],
            week=_week(int(v["week"]), reference), toa_s=v["toa"], i0_rad=v["i0"],
            omega_dot_radps=v["omega_dot"], sqrt_a_m05=v["sqrt_a"], omega0_rad=v["omega0"], w_rad=v["w"],
            m0_rad=v["m0"], af0_s=v["af0"], af1_sps=v["af1"],
        ))

    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("*"):
            if block is not None:
                close(block, start)
            block, start = {}, lineno
            continue
        if block is None:
            raise DataFormatError(path, lineno, f"expected a '******** Week ...' YUMA block header, found {line!r}")
        key, sep, value = line.partition(":")
        if not sep:
            raise DataFormatError(path, lineno, f"expected 'key: value', found {line!r}")
        field = _YUMA_KEYS.get(" ".join(key.lower().split()))
        if field is None:
            if _GLONASS_WORDS.search("\n".join(lines)):
                raise DataFormatError(path, lineno, f"key {key.strip()!r}: this looks like a GLONASS almanac in a "
                                      "YUMA-like 'key: value' layout; YUMA and SEM are GPS-only formats and GLONASS "
                                      "almanacs are read in the IAC .agl format (3 lines per slot, ICD GLONASS 5.1 "
                                      "section 4.5 parameters; see oins.sensors.gnss.almanac)")
            raise DataFormatError(path, lineno, f"unknown YUMA key {key.strip()!r} (expected one of: "
                                  f"{', '.join(sorted({k.split('(')[0].strip() for k in _YUMA_KEYS}))})")
        try:
            val = float(value)
        except ValueError:
            raise DataFormatError(path, lineno, f"not a number for {key.strip()!r}: {value.strip()!r}") from None
        if not math.isfinite(val):
            raise DataFormatError(path, lineno, f"NaN or infinity for {key.strip()!r}: {value.strip()!r}")
        if field in block:
            raise DataFormatError(path, lineno, f"{key.strip()!r} given twice in the block of line {start}")
        block[field] = (val, lineno)
    if block is not None:
        close(block, start)
    return _finish(GPS, records, path, "yuma")


# --- SEM -------------------------------------------------------------------------------


def parse_sem(path, reference: dt.date | dt.datetime | None = None) -> Almanac:
    """Parse a SEM almanac. ``reference`` resolves the 10-bit week (nearest week to that date)."""
    lines = [(i, l) for i, l in enumerate(_read(path), start=1) if l.strip()]
    if len(lines) < 2:
        raise DataFormatError(path, len(lines) or None, "SEM file needs the two header lines")
    ln, text = lines[0]
    head = text.split()
    n = _int(path, ln, head[0] if head else "", "number of records")
    _check_range(path, ln, "number of records", n, 1, 63)
    ln, text = lines[1]
    week_raw, toa = _floats(path, ln, text, 2, "week and time of applicability")
    week_int = _int(path, ln, str(week_raw), "week")
    _check_range(path, ln, "week", week_int, 0, 9999)
    _check_range(path, ln, "time of applicability", toa, 0.0, timescale.SECONDS_PER_WEEK)
    week = _week(week_int, reference)
    body = lines[2:]
    if len(body) != 8 * n:
        where = body[min(len(body), 8 * n) - 1][0] if body else ln
        raise DataFormatError(path, where, f"header says {n} records (8 lines each), found {len(body)} data lines")
    records = []
    for k in range(n):
        rec = body[8 * k: 8 * k + 8]
        prn = _int(path, rec[0][0], rec[0][1], "PRN")
        _check_range(path, rec[0][0], "PRN", prn, 1, 63)
        ecc, di, odot = _floats(path, rec[3][0], rec[3][1], 3, "e, delta_i, OmegaDot")
        sqa, om0, w = _floats(path, rec[4][0], rec[4][1], 3, "sqrtA, Omega0, omega")
        m0, af0, af1 = _floats(path, rec[5][0], rec[5][1], 3, "M0, af0, af1")
        health = _int(path, rec[6][0], rec[6][1], "health")
        _check_range(path, rec[3][0], "eccentricity", ecc, 0.0, 0.1)
        _check_range(path, rec[4][0], "sqrtA", sqa, 4000.0, 6000.0)
        records.append(GpsAlmanacRecord(
            prn=prn, healthy=health == 0, ecc=ecc, week=week, toa_s=toa,
            i0_rad=(SEM_I_REF_SC + di) * SEMICIRCLE_TO_RAD, omega_dot_radps=odot * SEMICIRCLE_TO_RAD,
            sqrt_a_m05=sqa, omega0_rad=om0 * SEMICIRCLE_TO_RAD, w_rad=w * SEMICIRCLE_TO_RAD,
            m0_rad=m0 * SEMICIRCLE_TO_RAD, af0_s=af0, af1_sps=af1,
        ))
    return _finish(GPS, records, path, "sem")


# --- IAC .agp / .agl -------------------------------------------------------------------


def _iac_records(path, lines):
    data = [(i, l) for i, l in enumerate(lines, start=1) if l.strip()]
    if len(data) % 3:
        raise DataFormatError(path, data[-1][0] if data else None,
                              f"IAC almanac has 3 lines per satellite; {len(data)} non-empty lines is not a multiple of 3")
    for k in range(0, len(data), 3):
        ln, text = data[k]
        hdr = text.split()
        if len(hdr) != 4:
            raise DataFormatError(path, ln, f"expected a record header 'dd mm yyyy code', found {text.strip()!r}")
        yield data[k + 1], data[k + 2]


def parse_agp(path, reference: dt.date | dt.datetime | None = None) -> Almanac:
    """Parse an IAC GPS almanac (``.agp``)."""
    records = []
    for (l1, t1), (l2, t2) in _iac_records(path, _read(path)):
        prn, health, week, toa, d, m, y, _t_oa, af0, af1, odot = _floats(path, l1, t1, 11, "PRN ... OmegaDot")
        om0, inc, w, ecc, sqa, m0 = _floats(path, l2, t2, 6, "Omega0 i omega e sqrtA M0")
        _date(path, l1, d, m, y)
        _check_range(path, l1, "PRN", prn, 1, 63)
        _check_range(path, l1, "week", week, 0, 9999)
        _check_range(path, l1, "toa", toa, 0.0, timescale.SECONDS_PER_WEEK)
        _check_range(path, l2, "eccentricity", ecc, 0.0, 0.1)
        _check_range(path, l2, "sqrtA", sqa, 4000.0, 6000.0)
        _check_range(path, l2, "inclination (semicircles)", inc, 0.2, 0.4)
        records.append(GpsAlmanacRecord(
            prn=int(prn), healthy=int(health) == 0, ecc=ecc, week=_week(int(week), reference), toa_s=toa,
            i0_rad=inc * SEMICIRCLE_TO_RAD, omega_dot_radps=odot * SEMICIRCLE_TO_RAD, sqrt_a_m05=sqa,
            omega0_rad=om0 * SEMICIRCLE_TO_RAD, w_rad=w * SEMICIRCLE_TO_RAD, m0_rad=m0 * SEMICIRCLE_TO_RAD,
            af0_s=af0, af1_sps=af1,
        ))
    return _finish(GPS, records, path, "agp")


def parse_agl(path, reference: dt.date | dt.datetime | None = None) -> Almanac:
    """Parse an IAC GLONASS almanac (``.agl``). ``reference`` is unused (dates are full)."""
    records = []
    for (l1, t1), (l2, t2) in _iac_records(path, _read(path)):
        slot, ch, health, d, m, y, t_lam, _tau_c, _tau_gps, tau_n = _floats(path, l1, t1, 10, "slot ... tau_n")
        lam, di, w, ecc, dT, dTdot = _floats(path, l2, t2, 6, "lambda delta_i omega epsilon delta_T delta_T_dot")
        _check_range(path, l1, "slot", slot, 1, 24)
        _check_range(path, l1, "frequency channel", ch, -7, 13)
        _check_range(path, l1, "t_lambda", t_lam, 0.0, timescale.SECONDS_PER_DAY + 1e4)
        _check_range(path, l2, "lambda (semicircles)", lam, -1.0, 1.0)
        _check_range(path, l2, "epsilon", ecc, 0.0, 0.03)
        _check_range(path, l2, "delta_T", dT, -3600.0, 3600.0)
        records.append(GlonassAlmanacRecord(
            slot=int(slot), channel=int(ch), healthy=int(health) == 1, day=_date(path, l1, d, m, y), t_lambda_s=t_lam,
            lambda_rad=lam * SEMICIRCLE_TO_RAD, delta_i_rad=di * SEMICIRCLE_TO_RAD, w_rad=w * SEMICIRCLE_TO_RAD,
            ecc=ecc, delta_t_s=dT, delta_t_dot=dTdot, tau_n_s=tau_n,
        ))
    return _finish(GLONASS, records, path, "agl")


_PARSERS = {"yuma": parse_yuma, "sem": parse_sem, "agp": parse_agp, "agl": parse_agl}
_SUFFIX = {".alm": "yuma", ".yuma": "yuma", ".txt": "yuma", ".al3": "sem", ".sem": "sem", ".agp": "agp", ".agl": "agl"}


def sniff_format(path) -> str:
    """Guess the format: from the suffix, else from the content."""
    suffix = Path(path).suffix.lower()
    if suffix in (".agp", ".agl", ".al3", ".sem"):
        return _SUFFIX[suffix]
    lines = _read(path)
    text = "\n".join(lines[:40])
    if "ID:" in text and "*" in text:
        return "yuma"
    first = lines[0].split() if lines else []
    if len(first) == 2 and first[0].isdigit():
        return "sem"
    raise DataFormatError(path, 1, "cannot tell the almanac format (expected YUMA, SEM, .agp or .agl)")


def load_almanac(path, reference: dt.date | dt.datetime | None = None, fmt: str | None = None) -> Almanac:
    """Parse an almanac file of any supported format (by suffix, else by content)."""
    fmt = fmt or sniff_format(path)
    if fmt not in _PARSERS:
        raise DataFormatError(path, None, f"unknown almanac format {fmt!r} (expected one of {sorted(_PARSERS)})")
    return _PARSERS[fmt](path, reference)


#: The almanacs shipped with the package (13 Sep 2018, the built-in scenarios' start day).
DEFAULT_FILES = {GPS: "gps_MCCJ_180913.agp", GLONASS: "glonass_MCCJ_180913.agl"}


def data_path(name: str) -> Path:
    """Path of a file shipped in ``oins.sensors.gnss`` package data."""
    return Path(str(resources.files("oins.sensors.gnss").joinpath("data", name)))


def default_almanacs() -> dict[str, Almanac]:
    """The packaged default almanacs, ``{"GPS": ..., "GLONASS": ...}``."""
    return {sysname: load_almanac(data_path(name)) for sysname, name in DEFAULT_FILES.items()}


def load_almanacs(paths: Sequence[str | Path] | None, reference=None) -> dict[str, Almanac]:
    """The defaults, replaced system by system by the user's files in ``paths``."""
    out = default_almanacs()
    for p in paths or ():
        alm = load_almanac(p, reference)
        out[alm.system] = alm
    return out
