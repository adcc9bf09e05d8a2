"""Scenario files (TOML) and their validation into typed models.

A scenario is one TOML file. Top-level keys: ``name``, ``description``, ``seed``; one
table per subsystem: ``[route]`` (here), and ``[imu]``, ``[gnss]``, ``[camera]``,
``[terrain]``, ``[[faults]]``, ``[filter]`` added by their subsystems. Unknown keys and
out-of-range values raise :class:`oins.errors.ScenarioError` naming the file, the key and
what was expected.
"""

from __future__ import annotations

import datetime as dt
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal, Sequence

import pydantic
from geographiclib.geodesic import Geodesic
from pydantic import Field, PrivateAttr, field_validator, model_validator

from oins import earth
from oins.errors import ScenarioError
from oins.schema_types import Section as _Strict
from oins.schema_types import describe_error

KMH_TO_MPS = 1000.0 / 3600.0
#: Routes keep clear of the poles, where latitude/longitude/heading kinematics are singular.
MAX_ROUTE_LAT_DEG = 85.0


class Waypoint(_Strict):
    """One waypoint: geodetic latitude/longitude in degrees, height above the ellipsoid in m."""

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    h_m: float = Field(ge=-500.0, le=30000.0)


class Route(_Strict):
    """``[route]``: waypoints and flight envelope."""

    waypoints: list[Waypoint] = Field(min_length=2)
    ground_speed_mps: float | None = Field(default=None, gt=0.0, le=400.0)
    ground_speed_kmh: float | None = Field(default=None, gt=0.0, le=1440.0)
    max_bank_deg: float = Field(default=15.0, gt=0.0, le=60.0)
    max_roll_rate_deg_s: float = Field(default=5.0, gt=0.0, le=90.0)
    max_pitch_deg: float = Field(default=15.0, gt=0.0, le=45.0)
    max_pitch_rate_deg_s: float = Field(default=2.0, gt=0.0, le=30.0)
    ellipsoid: Literal["WGS84", "PZ90.11"] = "WGS84"
    time_step_s: float = Field(default=0.01, gt=0.0, le=1.0)
    start_time_utc: dt.datetime = dt.datetime(2018, 9, 13, 8, 0, 0, tzinfo=dt.timezone.utc)
    #: the flight stops here, s (optional: a scenario that flies only the start of a route);
    #: ``--duration`` still shortens it, never lengthens it
    duration_s: float | None = Field(default=None, gt=0.0)

    @model_validator(mode="after")
    def _one_speed(self):
        if (self.ground_speed_mps is None) == (self.ground_speed_kmh is None):
            raise ValueError("give exactly one of ground_speed_mps or ground_speed_kmh")
        return self

    @model_validator(mode="after")
    def _clear_of_the_poles(self):
        # the ENU mechanization (lat, lon, heading) is singular at the poles
        ell = earth.get_ellipsoid(self.ellipsoid)
        geod = Geodesic(ell.a_m, ell.f)
        for i, (a, b) in enumerate(zip(self.waypoints[:-1], self.waypoints[1:])):
            line = geod.InverseLine(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
            n = max(2, int(line.s13 / 10000.0) + 2)
            top = max(abs(line.Position(line.s13 * k / (n - 1))["lat2"]) for k in range(n))
            if top > MAX_ROUTE_LAT_DEG:
                raise ValueError(f"leg {i}-{i + 1} reaches latitude {top:.2f} deg; routes must stay within "
                                 f"+-{MAX_ROUTE_LAT_DEG:g} deg (the local-level mechanization is singular at the poles)")
        return self

    @model_validator(mode="after")
    def _climbs_reachable(self):
        # a climb steeper than max_pitch_deg was flown at max pitch until the leg ended, and the
        # waypoint's height silently never reached
        ell = earth.get_ellipsoid(self.ellipsoid)
        geod = Geodesic(ell.a_m, ell.f)
        tan_max = math.tan(math.radians(self.max_pitch_deg))
        for i in range(1, len(self.waypoints)):
            a, b = self.waypoints[i - 1], self.waypoints[i]
            length = geod.Inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)["s12"]
            dh = b.h_m - a.h_m
            if abs(dh) > tan_max * length:
                need = math.degrees(math.atan2(abs(dh), length))
                raise ValueError(f"waypoints {i - 1} -> {i}: {dh:+.0f} m of height over {length / 1000:.3f} km "
                                 f"needs a flight-path angle of {need:.1f} deg, above max_pitch_deg = "
                                 f"{self.max_pitch_deg:g}")
        return self

    @field_validator("start_time_utc", mode="before")
    @classmethod
    def _iso_text(cls, v):
        # a TOML date-time arrives as a datetime; its ISO text (a JSON dump, an override) is accepted too
        if isinstance(v, str):
            try:
                return dt.datetime.fromisoformat(v)
            except ValueError:
                raise ValueError(f"expected a date-time such as 2018-09-13T08:00:00Z, got {v!r}") from None
        return v

    @field_validator("start_time_utc")
    @classmethod
    def _utc(cls, v: dt.datetime) -> dt.datetime:
        if v.tzinfo is None:
            return v.replace(tzinfo=dt.timezone.utc)
        return v.astimezone(dt.timezone.utc)

    @field_validator("waypoints")
    @classmethod
    def _distinct(cls, v: list[Waypoint]) -> list[Waypoint]:
        for i in range(1, len(v)):
            if (v[i].lat_deg, v[i].lon_deg) == (v[i - 1].lat_deg, v[i - 1].lon_deg):
                raise ValueError(f"waypoints {i - 1} and {i} are at the same position")
        return v

    def run_duration_s(self, requested_s: float | None = None) -> float | None:
        """The duration a run flies: ``requested_s`` (``--duration``) capped by ``duration_s``;
        None = to the last waypoint."""
        if self.duration_s is None:
            return requested_s
        return self.duration_s if requested_s is None else min(requested_s, self.duration_s)

    @property
    def speed_mps(self) -> float:
        return self.ground_speed_mps if self.ground_speed_mps is not None else self.ground_speed_kmh * KMH_TO_MPS

    def spec(self):
        """The route in SI units for :func:`oins.scenarios.trajectory.generate`."""
        from oins.scenarios.trajectory import RouteSpec

        return RouteSpec(
            waypoints_rad_m=tuple((math.radians(w.lat_deg), math.radians(w.lon_deg), w.h_m) for w in self.waypoints),
            speed_mps=self.speed_mps,
            max_bank_rad=math.radians(self.max_bank_deg),
            max_roll_rate_radps=math.radians(self.max_roll_rate_deg_s),
            max_pitch_rad=math.radians(self.max_pitch_deg),
            max_pitch_rate_radps=math.radians(self.max_pitch_rate_deg_s),
            time_step_s=self.time_step_s,
            ellipsoid=earth.get_ellipsoid(self.ellipsoid),
            duration_s=self.duration_s,
        )


# --- subsystem sections (added by their issues) -------------------------------------

from oins.sensors.imu_config import ImuSection  # noqa: E402  [imu] (issue 3)
from oins.sensors.gnss.config import Gnss, GnssFault  # noqa: E402  [gnss], GNSS [[faults]] (issue 4)
from oins.terrain.config import TerrainConfig  # noqa: E402  [terrain] (issue 5)
from oins.render.config import CameraConfig, LightConfig  # noqa: E402  [camera] (issue 5), [light] (issue 12)
from oins.vision.config import VisionConfig  # noqa: E402  [vision] (issue 6)
from oins.sensors.baro import BaroConfig  # noqa: E402  [baro]
from oins.sensors.radar_altimeter import RadarAltimeterConfig  # noqa: E402  [radar_altimeter]
from oins.fusion.filter_config import FilterConfig  # noqa: E402  [filter]
from oins.terrain.onboard_map import HeightMapConfig  # noqa: E402  [height_map]


class Scenario(_Strict):
    """A whole scenario file."""

    name: str = Field(min_length=1)
    description: str = ""
    seed: int = Field(default=0, ge=0)
    route: Route
    imu: ImuSection | None = None
    gnss: Gnss | None = None
    faults: list[GnssFault] = Field(default_factory=list)
    terrain: TerrainConfig | None = None
    camera: CameraConfig | None = None
    light: LightConfig | None = None  #: the sun and the air (default settings when absent)
    vision: VisionConfig | None = None
    baro: BaroConfig | None = None
    radar_altimeter: RadarAltimeterConfig | None = None
    filter: FilterConfig | None = None
    height_map: HeightMapConfig | None = None  #: the onboard map (default settings when absent)
    #: where the scenario came from (file path or built-in name), for messages of later checks
    _source: str = PrivateAttr(default="<scenario>")


def _key_label(key: str, overrides: dict[str, str] | None) -> str:
    """``key 'imu.grade'``, prefixed by the ``--set`` that touched it (``--set imu.grade=navy: key ...``)."""
    for okey, text in (overrides or {}).items():
        if key == okey or any(key.startswith(okey + c) or okey.startswith(key + c) for c in ".["):
            return f"--set {text}: key '{key}'"
    return f"key '{key}'"


def _format_error(source: str, err: pydantic.ValidationError, overrides: dict[str, str] | None = None,
                  data=None) -> str:
    """``source: key 'a.b': expected ...`` (:func:`oins.schema_types.describe_error`, whose key is
    the data's own: no union tags), the key labelled by the ``--set`` that touched it."""
    text = describe_error(err, data)
    if overrides and text.startswith("key '"):
        key = text[5:text.index("'", 5)]
        text = _key_label(key, overrides) + text[len(f"key '{key}'"):]
    return f"{source}: {text}"


def parse_scenario(data: dict, source: str = "<scenario>", overrides: dict[str, str] | None = None) -> Scenario:
    """Validate a scenario dict (as read from TOML); errors name ``source`` and the key (and the
    ``--set`` text when an override touched it: ``overrides`` maps dotted keys to those texts)."""
    try:
        sc = Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ScenarioError(_format_error(source, exc, overrides, data)) from None
    sc._source = source
    _check_across_sections(sc, source, overrides)
    return sc


def _check_across_sections(sc: Scenario, source: str, overrides: dict[str, str] | None = None) -> None:
    """Checks that need two sections or the file system, done at load so that ``oins fly``
    fails before it writes anything."""
    from oins.errors import ValidationError

    def key(k: str) -> str:
        return _key_label(k, overrides)

    if sc.imu is not None:
        try:
            sc.imu.decimation(sc.route.time_step_s)
        except ValidationError:
            raise ScenarioError(f"{source}: {key('imu.rate_hz')}: expected 1 / (route.time_step_s * integer) "
                                f"with time_step_s = {sc.route.time_step_s} s (got {sc.imu.rate_hz!r})") from None
    if sc.faults and sc.gnss is None:
        raise ScenarioError(f"{source}: {key('faults')}: GNSS faults need a [gnss] section (none in this file)")
    files = []
    if sc.gnss is not None and sc.gnss.almanac is not None:
        files += [("gnss.almanac", p) for p in sc.gnss.almanac_paths()]
    if sc.terrain is not None:
        if sc.terrain.source == "dem" and sc.terrain.dem_path:
            files.append(("terrain.dem_path", sc.terrain.dem_path))
        if sc.terrain.orthophoto_path:
            files.append(("terrain.orthophoto_path", sc.terrain.orthophoto_path))
    for k, p in files:
        if not Path(p).is_file():
            raise ScenarioError(f"{source}: {key(k)}: no such file {p!r} (relative paths are taken from "
                                "the current directory)")


# --- command-line overrides (`--set section.key=value`) -------------------------------


def parse_override(text: str) -> tuple[list[str | int], object]:
    """Split one ``--set`` text ``section.key=value`` into its key path and value.

    The value is read as a TOML value (``3``, ``2.5``, ``true``, ``[0.1, 0, 0]``, ``"x"``,
    ``{ a = 1 }``, a date) and, when it is none, taken as a plain string (``navigation``).
    Path parts that are integers index arrays of tables (``faults.0.end_s``).

    Raises
    ------
    ScenarioError : no ``=``, or an empty key part.
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not sep or not key or any(not p.strip() for p in parts):
        raise ScenarioError(f"--set {text!r}: expected section.key=value (e.g. imu.grade=navigation)")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"] if value.strip() else value
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return [p.strip() for p in parts], parsed


def apply_overrides(data: dict, overrides: Sequence[str], source: str = "<scenario>") -> dict[str, str]:
    """Apply ``--set`` texts to a raw scenario dict (as read from TOML), in order, in place.

    A missing table on the way is created (``--set filter.baro=false`` adds a ``[filter]``);
    an array of tables is indexed by an integer part (``faults.0.end_s=2000``).
    Returns the dotted keys touched, mapped to their ``--set`` texts (for error messages).

    Raises
    ------
    ScenarioError : a malformed text, a path through a value that is not a table, an index
        out of range; one line naming the ``--set`` text.
    """
    touched: dict[str, str] = {}
    for text in overrides:
        parts, value = parse_override(text)
        cur: object = data
        where = ""
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(cur, list):
                try:
                    idx = int(part)
                except ValueError:
                    raise ScenarioError(f"{source}: --set {text}: '{where}' is an array: index it with an "
                                        f"integer (got {part!r})") from None
                if not -len(cur) <= idx < len(cur):
                    raise ScenarioError(f"{source}: --set {text}: '{where}' has {len(cur)} entries (index {idx})")
                if last:
                    cur[idx] = value
                else:
                    cur = cur[idx]
                where += f"[{idx}]"
                continue
            if not isinstance(cur, dict):
                raise ScenarioError(f"{source}: --set {text}: '{where}' is a value, not a table")
            if last:
                cur[part] = value
            else:
                cur = cur.setdefault(part, {})
            where += ("." if where else "") + part
        touched[".".join(p if not p.isdigit() else f"[{p}]" for p in parts).replace(".[", "[")] = text
    return touched


BUILTIN_PACKAGE = "oins.scenarios"


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    files = resources.files(BUILTIN_PACKAGE).joinpath("builtin")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of the built-in scenario ``name``."""
    return resources.files(BUILTIN_PACKAGE).joinpath("builtin", f"{name}.toml").read_text(encoding="utf-8")


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path.

    ``overrides``: ``--set`` texts (``section.key=value``, see :func:`apply_overrides`), applied
    to the file's tables before validation, so a bad value fails like a bad file (naming the
    ``--set`` text). The scenario's ``seed`` key may be overridden too (``seed=5``): unlike
    ``oins fly --seed``, that also changes the terrain.
    """
    text: str
    source = str(name_or_path)
    path = Path(name_or_path)
    if str(name_or_path) in builtin_names() and not path.is_file():
        text = builtin_text(str(name_or_path))
        source = f"built-in scenario '{name_or_path}'"
    else:
        if not path.is_file():
            raise ScenarioError(
                f"{source}: no such scenario file, and not a built-in name (built-ins: {', '.join(builtin_names())})"
            )
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(f"{source}: cannot read: {exc}") from None
    return parse_scenario_text(text, source, overrides)


def parse_scenario_text(text: str, source: str = "<scenario>", overrides: Sequence[str] = ()) -> Scenario:
    """Parse and validate the TOML text of a scenario (with ``--set`` ``overrides``, see
    :func:`load_scenario`); errors name ``source`` and the key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    touched = apply_overrides(data, overrides, source) if overrides else None
    return parse_scenario(data, source, touched)
