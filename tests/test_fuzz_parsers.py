"""Property-based tests of every parser of user input: mutated inputs either parse to a valid
object or raise the project's own error (oins.errors) with a message that names the file and
the key or line; never another exception.

Parsers: scenario TOML (``parse_scenario_text``), almanacs (YUMA, SEM, IAC .agp/.agl), DEMs
(ESRI ASCII grid, SRTM .hgt, GeoTIFF), the dataset reader of ``oins detectors`` and the
vision baselines of ``oins regress``. Each test is bounded (``max_examples``, no deadline);
the module runs in about 20 s on the shared 2-core machine.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oins.errors import OinsError

DATA = Path(__file__).parent / "data"
FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# --- scenario TOML -----------------------------------------------------------------------------

_DEMO = resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text(encoding="utf-8")
BASE_TOML = _DEMO + """
[vision]
harris_k = 0.04
grid = [8, 6]
ratio = 0.8

[[faults]]
kind = "gnss_wave"
system = "GPS"
prn = 5
start_s = 10.0
end_s = 20.0
c0_m = 5.0
c1_mps = 0.05

[[faults]]
kind = "gnss_spoofing"
start_s = 5.0
offset_rate_enu_mps = [5.0, 0.0, 0.0]
"""

_KEY_LINE = re.compile(r"^(?P<key>[A-Za-z_][A-Za-z0-9_]*)\s*=\s*(?P<value>[^\[{].*?)\s*(#.*)?$")


def _key_lines(text: str) -> list[tuple[int, str, str]]:
    """(line index, section, key) of every one-line ``key = value`` of ``text``."""
    out, section = [], ""
    for i, line in enumerate(text.splitlines()):
        head = re.match(r"^\[\[?([a-z_]+)\]\]?", line)
        if head:
            section = head.group(1)
            continue
        m = _KEY_LINE.match(line)
        if m:
            out.append((i, section, m.group("key")))
    return out


KEY_LINES = _key_lines(BASE_TOML)
SECTIONS = sorted({s for _, s, _ in KEY_LINES if s})


def _toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


VALUES = st.one_of(
    st.sampled_from(['"640"', "true", "false", "nan", "inf", "-inf", "+inf", "1e308", "-1e308", "0", "-1", "1",
                     "0.5", "1e-9", "[]", "[1, 2]", "[nan, 0.0, 0.0]", "[1.0, 2.0, 3.0, 4.0]", "{}", '""', '"x"',
                     "2018-09-13T08:00:00Z", "2018-09-13", "08:00:00", "9223372036854775807", "-0.0",
                     '["GPS", "Galileo"]', '{ a = 1 }', "[[1, 2], [3]]", '"nan"', "1_000", "0x10"]),
    st.floats(allow_nan=True, allow_infinity=True).map(_toml_float),
    st.integers(min_value=-(2 ** 63), max_value=2 ** 63 - 1).map(str),
    st.text(alphabet=st.characters(codec="ascii", exclude_characters='"\\\n\r'), max_size=8).map(lambda t: f'"{t}"'),
)


@st.composite
def mutated_scenarios(draw):
    """(TOML text, list of (section, key) whose value was replaced or deleted, kinds of mutation)."""
    lines = BASE_TOML.splitlines()
    touched, kinds = [], set()
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "value", "value", "delete", "extra", "waypoint", "section"]))
        kinds.add(kind)
        if kind in ("value", "delete"):
            i, section, key = draw(st.sampled_from(KEY_LINES))
            if lines[i].startswith("#"):
                continue
            lines[i] = f"{key} = {draw(VALUES)}" if kind == "value" else "# (deleted)"
            touched.append((section, key))
        elif kind == "extra":
            i, section, _ = draw(st.sampled_from(KEY_LINES))
            lines.insert(i + 1, f"bogus_key_{draw(st.integers(0, 9))} = 1")
            touched.append((section, "bogus_key"))
        elif kind == "waypoint":
            text = "\n".join(lines)
            field = draw(st.sampled_from(["lat_deg", "lon_deg", "h_m"]))
            matches = list(re.finditer(rf"{field} = [-0-9.]+", text))
            m = matches[draw(st.integers(0, len(matches) - 1))]
            text = text[:m.start()] + f"{field} = {draw(VALUES)}" + text[m.end():]
            lines = text.splitlines()
            touched.append(("route", "waypoints"))
        else:  # remove a whole section header: its keys land in the previous table
            section = draw(st.sampled_from(SECTIONS))
            lines = [ln for ln in lines if ln.strip() != f"[{section}]"]
            touched.append((section, section))
            break
    return "\n".join(lines) + "\n", touched, kinds


@FUZZ
@given(mutated_scenarios())
def test_scenario_loader_accepts_or_names_the_key(case):
    from oins.errors import ScenarioError
    from oins.scenarios.schema import Scenario, parse_scenario_text

    text, touched, kinds = case
    try:
        sc = parse_scenario_text(text, "fuzz.toml")
    except ScenarioError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml: "), msg
        assert "\n" not in msg
        if "malformed TOML" in msg:
            return  # the TOML layer names the line and column
        assert "key '" in msg, msg
        if len(touched) == 1 and kinds <= {"value", "delete", "waypoint"}:
            section, key = touched[0]
            # the key itself, or its table (a check across keys of the table names the table)
            assert key in msg or (section and f"key '{section}" in msg), (touched, msg)
        return
    assert isinstance(sc, Scenario)
    # the validation pass before a run takes it too, or refuses it in the same way
    from oins.scenarios.preflight import check_scenario

    try:
        check_scenario(sc, "fly", duration_s=10.0)
    except OinsError as exc:
        assert "\n" not in str(exc) and "key '" in str(exc), str(exc)
    # whatever was accepted is finite and of the declared types (strict schema)
    for name in ("imu", "gnss", "camera", "terrain", "vision", "baro", "radar_altimeter", "filter"):
        sec = getattr(sc, name)
        if sec is not None:
            _assert_finite(sec.model_dump(), f"{name}")
    _assert_finite(sc.route.model_dump(), "route")


def _assert_finite(obj, where):
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return
    if isinstance(obj, float):
        assert math.isfinite(obj), where
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _assert_finite(v, f"{where}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _assert_finite(v, f"{where}[{i}]")


# --- byte and text mutations of files ------------------------------------------------------------


NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")
TOKENS = [b"nan", b"inf", b"-inf", b"1e999", b"-1", b"0", b"x", b"", b"99999999999999999999", b"1.5", b"-0.0", b"\xff",
          b"1e-320"]


@st.composite
def mutated_bytes(draw, base: bytes):
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "delete_line", "dup_line", "token", "token",
                                     "empty"]))
        if kind == "truncate" and data:
            del data[draw(st.integers(0, len(data) - 1)):]
        elif kind == "flip" and data:
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        elif kind == "insert":
            i = draw(st.integers(0, len(data)))
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif kind in ("delete_line", "dup_line"):
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            if kind == "delete_line":
                del lines[i]
            else:
                lines.insert(i, lines[i])
            data = bytearray(b"\n".join(lines))
        elif kind == "token":
            nums = list(NUMBER.finditer(bytes(data)))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                data[m.start():m.end()] = draw(st.sampled_from(TOKENS))
        elif kind == "empty":
            data = bytearray()
    return bytes(data)


@pytest.fixture(scope="module")
def scratch():
    d = Path(tempfile.mkdtemp(prefix="oins-fuzz-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def _almanac_files():
    from oins.sensors.gnss.almanac import data_path

    return {name: data_path(name).read_bytes() for name in (
        "gps_MCCJ_180913.agp", "glonass_MCCJ_180913.agl", "yuma_gps_week2086_2020-01-01_maast.alm",
        "sem_gps_week387_gpstk.al3")}


ALMANACS = _almanac_files()


def _read_mutated(scratch: Path, case, read, errors):
    """Write ``case`` = (file name, bytes) and ``read`` it: the object read, or None when it
    raised one of ``errors`` with a one-line message that names the file."""
    name, data = case
    path = scratch / name
    path.write_bytes(data)
    try:
        return read(path)
    except errors as exc:
        assert str(path) in str(exc) and "\n" not in str(exc), str(exc)
        return None


@FUZZ
@given(st.sampled_from(sorted(ALMANACS)).flatmap(lambda n: st.tuples(st.just(n), mutated_bytes(ALMANACS[n]))))
def test_almanac_readers_parse_or_name_the_file(scratch, case):
    import datetime as dt

    from oins.errors import DataFormatError
    from oins.sensors.gnss.almanac import Almanac, load_almanac

    alm = _read_mutated(scratch, case, lambda p: load_almanac(p, reference=dt.date(2018, 9, 13)), DataFormatError)
    if alm is None:
        return
    assert isinstance(alm, Almanac) and len(alm) > 0
    for r in alm.records:
        for k, v in vars(r).items():
            if isinstance(v, float):
                assert math.isfinite(v), (k, v)


def _ascii_grid() -> bytes:
    rows = "\n".join(" ".join(f"{1000 + 3 * r - 2 * c}" for c in range(6)) for r in range(5))
    return f"ncols 6\nnrows 5\nxllcorner 45.0\nyllcorner 45.0\ncellsize 0.01\nNODATA_value -9999\n{rows}\n".encode()


DEMS = {"dem.asc": _ascii_grid(),
        "N45E045.hgt": (1000 + np.arange(31 * 31).reshape(31, 31) % 300).astype(">i2").tobytes(),
        "dem.tif": (DATA / "srtm_bigtujunga_crop200.tif").read_bytes()}


@FUZZ
@given(st.sampled_from(sorted(DEMS)).flatmap(lambda n: st.tuples(st.just(n), mutated_bytes(DEMS[n]))))
def test_dem_readers_parse_or_name_the_file(scratch, case):
    from oins.errors import DataFormatError, InputError
    from oins.terrain.dem import DemGrid, load_dem

    dem = _read_mutated(scratch, case, load_dem, (DataFormatError, InputError))
    if dem is None:
        return
    assert isinstance(dem, DemGrid)
    h = dem.heights_m
    assert h.ndim == 2 and not np.isinf(h).any() and np.isfinite(h).any()
    assert np.isfinite(dem.transform).all()


# --- dataset reader and vision baselines -------------------------------------------------------------


class _Base:
    """A dataset's root and file contents (short repr: hypothesis prints the fixtures of a failure)."""

    def __init__(self, root: Path, make):
        self.root = root
        self.files = make(root)

    def __repr__(self):
        return f"<dataset {self.root}>"


@pytest.fixture(scope="module")
def tiny_dataset(scratch, make_tiny_dataset):
    return _Base(scratch / "dataset-base", make_tiny_dataset)


DATASET_FILES = ["dataset.json", "mav0/cam0/poses.csv", "mav0/cam0/depth/1000.tiff", "mav0/cam0/data/2000.png",
                 "mav0/correspondences/1000_2000.csv"]


@settings(FUZZ, max_examples=100)
@given(st.sampled_from(DATASET_FILES), st.data())
def test_dataset_reader_opens_or_names_the_file(scratch, tiny_dataset, name, data):
    from oins.errors import DataFormatError
    from oins.vision.dataset import Dataset

    base, files = tiny_dataset.root, tiny_dataset.files
    root = scratch / "dataset-mutated"
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(base, root)
    (root / name).write_bytes(data.draw(mutated_bytes(files[name])))
    try:
        ds = Dataset(root)
    except DataFormatError as exc:
        assert str(root) in str(exc) and "\n" not in str(exc), str(exc)
        return
    for q in ds.pairs:  # what was accepted is usable: the evaluation's reads succeed
        assert ds.depth(q["frame1"]).shape == (24, 32)
        ds.pose(q["frame2"])


BASELINE = {"format": "oins-vision-baseline-1", "scenario": "demo", "duration_s": 10.0, "seed": 7, "overrides": {},
            "scores": {"mean_tracks": 150.0, "match_precision": 0.99, "median_track_err_px": 0.12,
                       "mean_track_length": 8.5}}
JSON_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10, 10 ** 20), st.floats(allow_nan=True),
                        st.text(max_size=5), st.lists(st.integers(), max_size=2), st.dictionaries(st.text(max_size=3),
                                                                                                 st.integers(), max_size=2))


@st.composite
def mutated_baselines(draw):
    doc = json.loads(json.dumps(BASELINE))
    for _ in range(draw(st.integers(1, 3))):
        where = doc if draw(st.booleans()) else doc["scores"] if isinstance(doc.get("scores"), dict) else doc
        key = draw(st.sampled_from(sorted(where) + ["extra"]))
        if draw(st.booleans()):
            where[key] = draw(JSON_VALUES)
        else:
            where.pop(key, None)
    text = json.dumps(doc, allow_nan=True)
    if draw(st.booleans()):
        text = draw(mutated_bytes(text.encode())).decode("latin-1")
    return text


@FUZZ
@given(mutated_baselines())
def test_baseline_reader_loads_or_names_the_file(scratch, text):
    from oins.vision.regress import SCORES, load_baseline

    path = scratch / "baseline.json"
    path.write_bytes(text.encode("latin-1"))
    try:
        base = load_baseline(path)
    except OinsError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc), str(exc)
        return
    assert set(SCORES) <= set(base["scores"])
    assert math.isfinite(base["duration_s"]) and base["duration_s"] > 0
