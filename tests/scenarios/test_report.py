"""report.html: one self-contained page, parsed by html.parser always and opened in headless
Chromium where it is installed (the Makefile's `make test` installs Debian's `chromium`)."""

import base64
import html.parser
import io as _io
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from oins.cli import main
from oins.scenarios.report import build_report

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny-20s.toml"


class _Page(html.parser.HTMLParser):
    """Collects images, headings, external references and text of a page."""

    def __init__(self):
        super().__init__()
        self.images, self.headings, self.external, self.scripts_src = [], [], [], []
        self._h = None
        self.text = []
        self.body_attrs = {}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "body":
            self.body_attrs = a
        if tag == "img":
            self.images.append(a)
        if tag in ("h1", "h2"):
            self._h = ""
        for key in ("src", "href"):
            v = a.get(key)
            if v is not None and not v.startswith("data:") and not v.startswith("#"):
                self.external.append(v)
        if tag == "script" and a.get("src"):
            self.scripts_src.append(a["src"])

    def handle_endtag(self, tag):
        if tag in ("h1", "h2") and self._h is not None:
            self.headings.append(self._h)
            self._h = None

    def handle_data(self, data):
        if self._h is not None:
            self._h += data
        self.text.append(data)


def _parse(path):
    p = _Page()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _decode_images(page):
    """Every inline image decodes (PIL) to a picture that is not one flat colour."""
    from PIL import Image

    sizes = []
    for img in page.images:
        head, b64 = img["src"].split(",", 1)
        assert head in ("data:image/png;base64", "data:image/jpeg;base64")
        im = np.asarray(Image.open(_io.BytesIO(base64.b64decode(b64))).convert("RGB"))
        assert im.shape[0] > 100 and im.shape[1] > 100
        assert im.reshape(-1, 3).std(axis=0).max() > 5.0  # something is drawn
        sizes.append(im.shape)
    return sizes


def test_report_of_a_camera_run_is_self_contained(camera_run):
    run, m = camera_run
    page = _parse(run / "report.html")
    assert not page.external and not page.scripts_src  # offline: no CDN, no file beside it
    for h in ("Main figures", "Navigation errors", "Track", "Satellites", "Filter measurements and consistency",
              "Altimeters", "Camera tracks", "All metrics"):
        assert h in page.headings, h
    alts = " | ".join(i["alt"] for i in page.images)
    for what in ("+-3 sigma", "hill-shade", "C/N0", "NEES", "tracks per frame", "tracked points (red)"):
        assert what in alts, what
    # the preview frames with their tracks: one picture per preview frame
    assert sum("tracked points (red)" in i["alt"] for i in page.images) == len(m["render"]["preview_frames"])
    assert int(page.body_attrs["data-plots"]) == len(page.images)
    _decode_images(page)
    text = " ".join(page.text)
    assert f"{m['filter']['horizontal_error_m']['rmse']:.4g}" in text


def test_report_without_camera_filter_or_gnss(tmp_path, tiny_scenario):
    """Absent sections are left out, the rest still comes."""
    from oins.scenarios.runner import fly

    sc = tiny_scenario.model_copy(update={"filter": None, "gnss": None})
    fly(sc, tmp_path, duration_s=8.0)
    page = _parse(tmp_path / "report.html")
    assert "Navigation errors" in page.headings and "Track" in page.headings
    for h in ("Satellites", "Camera tracks", "Filter measurements and consistency"):
        assert h not in page.headings
    assert "free-inertial errors against the truth" in [i["alt"] for i in page.images]
    _decode_images(page)
    # truth only
    fly(sc.model_copy(update={"imu": None, "baro": None}), tmp_path / "bare", duration_s=3.0)
    page = _parse(tmp_path / "bare" / "report.html")
    assert page.headings[1:] == ["Main figures", "Track", "All metrics"]


def test_same_run_same_report(tmp_path, tiny_scenario):
    from oins.scenarios.runner import fly

    for d in ("a", "b"):
        fly(tiny_scenario, tmp_path / d, duration_s=5.0)
    assert (tmp_path / "a" / "report.html").read_bytes() == (tmp_path / "b" / "report.html").read_bytes()


def test_oins_report_command(tmp_path, nav_run, capsys):
    run, _ = nav_run
    assert main(["report", str(run), "--out", str(tmp_path / "r.html")]) == 0
    assert "wrote" in capsys.readouterr().out
    text, plots = build_report(run)
    assert (tmp_path / "r.html").read_text(encoding="utf-8") == text and plots >= 5
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "no metrics.json" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "empty" / "report.html").exists()


def test_fly_prints_the_main_figures(tmp_path, capsys):
    assert main(["fly", str(TINY), "--out", str(tmp_path), "--duration", "5"]) == 0
    out = capsys.readouterr().out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert "filter horizontal error, RMS" in out and f"{m['filter']['horizontal_error_m']['rmse']:.4g} m" in out
    assert "report.html" in out and (tmp_path / "report.html").exists()
    assert "report.html" in m["files"]


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (make test installs it)")
def test_report_in_headless_chromium(camera_run, tmp_path):
    """Chromium loads the page offline, every plot decodes (counted by the page's own script)
    and the screenshot shows them (no blank page)."""
    from PIL import Image

    run, _ = camera_run
    url = (run / "report.html").resolve().as_uri()
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             f"--user-data-dir={tmp_path / 'profile'}", "--no-first-run", "--disable-extensions"]
    dom = subprocess.run(flags + ["--virtual-time-budget=5000", "--dump-dom", url], capture_output=True,
                         text=True, timeout=180)
    assert dom.returncode == 0, dom.stderr[-2000:]
    p = _Page()
    p.feed(dom.stdout)
    n = int(p.body_attrs["data-plots"])
    assert n >= 10
    assert p.body_attrs.get("data-plots-rendered") == str(n)  # every <img> decoded in the browser
    shot = tmp_path / "report.png"
    r = subprocess.run(flags + ["--window-size=1200,9000", f"--screenshot={shot}", url], capture_output=True,
                       text=True, timeout=180)
    assert r.returncode == 0 and shot.exists(), r.stderr[-2000:]
    im = np.asarray(Image.open(shot).convert("RGB")).astype(float)
    rows_drawn = np.mean(im.std(axis=1).max(axis=1) > 10.0)  # rows that are not one flat colour
    assert rows_drawn > 0.5
    shutil.copy(shot, run / "report-screenshot.png")  # kept beside the run for a look


def test_metrics_are_read_in_the_present_and_the_planned_layout():
    """The report, the closing table and campaigns read `metrics["filter"]` both in the old
    layout (`horizontal_error_rms_m`, `nees_mean`) and the present one (`horizontal_error_m:
    {rmse, p95, max, final}`, `nees: {position, velocity, attitude, all}`), and skip what is absent."""
    from oins.scenarios.runfiles import main_figures, nees_entries, pick, summary_table, whole_nees

    old = {"duration_s": 10.0, "distance_m": 300.0,
           "filter": {"horizontal_error_rms_m": 1.5, "horizontal_error_95_m": 2.5, "nees_mean": 8.0, "nees_dof": 9}}
    new = {"duration_s": 10.0, "distance_m": 300.0,
           "filter": {"horizontal_error_m": {"rmse": 1.5, "p95": 2.5, "max": 3.0, "final": 1.0},
                      "vertical_error_m": {"rmse": 2.0, "p95": 4.0},
                      "nees": {"position": 3.1, "velocity": {"mean": 2.9, "dof": 3}, "attitude": None,
                               "all": {"mean": 9.2, "dof": 9}}}}
    for m in (old, new):
        figs = {f.key: v for f, v in main_figures(m)}
        assert figs["filter_horizontal_rms_m"] == 1.5 and figs["filter_horizontal_95_m"] == 2.5
        assert "vision_mean_tracks" not in figs
        assert "filter horizontal error, RMS" in summary_table(m)
    assert {f.key for f, _ in main_figures(new)} >= {"filter_horizontal_max_m", "filter_vertical_95_m"}
    assert nees_entries(old) == [("nees", 8.0, 9)]
    assert nees_entries(new) == [("nees_position", 3.1, 3), ("nees_velocity", 2.9, 3), ("nees_all", 9.2, 9)]
    assert whole_nees(new) == ("nees_all", 9.2, 9) and whole_nees(old) == ("nees", 8.0, 9)
    assert {f.key: v for f, v in main_figures(new)}["filter_nees_mean"] == 9.2
    assert pick({"a": {"b": float("nan")}}, "a.b", "a.c") is None and pick({"a": True}, "a") is None
    assert summary_table({"duration_s": 1.0, "distance_m": 30.0}).count("\n") == 1


def test_vision_figures_read_block_by_block_equal_the_whole_table():
    """The report reads features a row group at a time (the whole seed route's table is 6
    million rows): blocks that split frames give the per-frame counts, first observations,
    match-error histogram and preview rows of the whole table."""
    from oins.scenarios.report import _MATCH_ERR_BINS_PX, vision_digest
    from oins.scenarios.runfiles import Table

    rng = np.random.default_rng(0)
    n_frames = 40
    per = rng.integers(0, 30, n_frames)
    frame = np.repeat(np.arange(n_frames), per)
    n = len(frame)
    cols = ("t_s", "frame", "track_id", "u_px", "v_px", "n_obs", "match_err_px")
    d = np.column_stack([0.5 * frame, frame, rng.integers(0, 200, n), rng.uniform(0, 640, n), rng.uniform(0, 480, n),
                         rng.integers(1, 4, n), np.where(rng.random(n) < 0.3, np.nan, rng.exponential(0.4, n))])
    cuts = np.sort(rng.choice(np.arange(1, n), 7, replace=False))
    blocks = [Table(cols, b) for b in np.split(d, cuts)]
    got = vision_digest(iter(blocks), [(10.0, 4.5)])
    seen = per > 0
    assert np.array_equal(got["tracked"], per[seen])
    assert np.array_equal(got["t_frame"], 0.5 * np.arange(n_frames)[seen])
    assert np.array_equal(got["new"], np.bincount(frame[d[:, 5] <= 1], minlength=n_frames)[seen])
    e = d[:, 6][np.isfinite(d[:, 6])]
    assert np.array_equal(got["match_err_hist"], np.histogram(np.clip(e, 0, 3), _MATCH_ERR_BINS_PX)[0])
    want = d[(d[:, 0] >= 5.5) & (d[:, 0] <= 10.0)][:, :5]
    assert np.array_equal(got["near"].data, want)
    assert vision_digest(iter([Table(cols[:3], d[:, :3])]), []) is None
