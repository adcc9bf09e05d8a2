"""``report.html``: one self-contained page (plots as inline base64 PNG, no external file) of a run.

Built from the run folder alone (``metrics.json``, the tables, ``scenario.json``, the preview
frames), so that ``oins report RUN_DIR`` rebuilds it for any finished run and a scenario
without camera, filter or GNSS gets the sections it has. Sections: main figures; navigation
errors with their +-3 sigma bounds (filter) and the free-inertial errors; the track over a
hill-shade of the terrain with GNSS outages and integrity events (filter rejections, RAIM
alarms) marked; satellites tracked and C/N0; filter rows, rejections and NEES; altimeters;
tracks per frame; preview frames with their tracks drawn; every metric.

Wall-clock timings are left out (they are in ``metrics.json``), so the same scenario and seed
give the same bytes. Plots are drawn with matplotlib's Agg canvas (no pyplot state).
"""

from __future__ import annotations

import base64
import html
import io as _io
import logging
import math
from pathlib import Path


import numpy as np

from oins import io
from oins.scenarios.runfiles import RunFolder, format_figure, main_figures, whole_nees

log = logging.getLogger(__name__)

#: Preview frames drawn with their tracks (at most).
MAX_FRAMES = 4
#: Track history drawn on a frame, frames.
TRACK_TAIL_FRAMES = 8
#: Hill-shade grid (cells a side) under the track.
HILLSHADE_CELLS = 160
_OUTAGE_COLOUR = "#d62728"
_SYSTEM_COLOUR = {1: "#1f77b4", 2: "#ff7f0e"}
_SYSTEM_NAME = {1: "GPS", 2: "GLONASS"}


def new_figure(w_in: float, h_in: float, margins: bool = True):
    """A figure on its own Agg canvas; fixed margins (constrained layout costs seconds a plot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=100)
    FigureCanvasAgg(fig)
    if margins:
        fig.subplots_adjust(left=0.75 / w_in, right=1 - 0.25 / w_in, bottom=0.5 / h_in, top=1 - 0.15 / h_in,
                            hspace=0.12, wspace=0.3)
    return fig


def _encode(fig, fmt: str = "png") -> str:
    """The figure as base64 PNG (plots) or JPEG (rendered frames: photos, 5x smaller)."""
    buf = _io.BytesIO()
    if fmt == "jpeg":
        fig.savefig(buf, format="jpeg", pil_kwargs={"quality": 85})
    else:
        fig.savefig(buf, format="png", metadata={"Software": None})
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _shade_outages(ax, outages):
    for a, b in outages:
        ax.axvspan(a, b, color=_OUTAGE_COLOUR, alpha=0.12, lw=0)


class Page:
    """An HTML page being built: headings, paragraphs, tables and inline plots."""

    def __init__(self):
        self.parts: list[str] = []
        self.plots = 0

    def h2(self, text: str):
        self.parts.append(f"<h2>{html.escape(text)}</h2>")

    def p(self, text: str):
        self.parts.append(f"<p>{html.escape(text)}</p>")

    def plot(self, fig, alt: str, fmt: str = "png"):
        self.plots += 1
        self.parts.append(f'<figure><img class="plot" alt="{html.escape(alt)}" '
                          f'src="data:image/{fmt};base64,{_encode(fig, fmt)}"><figcaption>{html.escape(alt)}'
                          "</figcaption></figure>")

    def document(self, title: str) -> str:
        """The whole self-contained page."""
        return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
                f"<style>{PAGE_CSS}</style><script>{PAGE_SCRIPT}</script></head>\n"
                f'<body data-plots="{self.plots}"><h1>{html.escape(title)}</h1>\n' + "\n".join(self.parts)
                + "\n</body></html>\n")

    def table(self, rows, header=None):
        out = ['<table>']
        if header:
            out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
        for r in rows:
            out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>")
        out.append("</table>")
        self.parts.append("".join(out))


# --- sections ---------------------------------------------------------------------------

def _section_summary(run: RunFolder, page: Page):
    m = run.metrics
    page.h2("Main figures")
    rows = [("duration", format_figure(m.get("duration_s", float("nan")), "s")),
            ("distance", format_figure(m.get("distance_m", float("nan")) / 1000.0, "km"))]
    src = (m.get("outputs") or {}).get("estimate")
    if src:
        rows.append(("navigation estimate", src.replace("_", " ")))
    if isinstance(m.get("trajectory"), dict):
        rows.append(("trajectory", f"recorded: {m['trajectory'].get('source', '')}"))
    rows += [(f.label, format_figure(v, f.unit)) for f, v in main_figures(m)]
    page.table(rows)


def _section_errors(run: RunFolder, page: Page, outages):
    nav = run.table("nav")
    fi = run.table("free_inertial")
    if nav is None and fi is None:
        return
    page.h2("Navigation errors")
    if nav is not None and nav.has("t_s", "err_e_m", "sigma_e_m"):
        blocks = [("position", "m", ("err_e_m", "err_n_m", "err_u_m"), ("sigma_e_m", "sigma_n_m", "sigma_u_m")),
                  ("velocity", "m/s", ("err_ve_mps", "err_vn_mps", "err_vu_mps"),
                   ("sigma_ve_mps", "sigma_vn_mps", "sigma_vu_mps")),
                  ("attitude", "deg", ("err_phi_e_deg", "err_phi_n_deg", "err_phi_u_deg"),
                   ("sigma_phi_e_deg", "sigma_phi_n_deg", "sigma_phi_u_deg"))]
        blocks = [b for b in blocks if nav.has(*b[2], *b[3])]
        fig = new_figure(11, 6.5)
        axes = fig.subplots(3, len(blocks), sharex=True, squeeze=False)
        t = nav["t_s"]
        for j, (name, unit, errs, sigs) in enumerate(blocks):
            for i, (e, s) in enumerate(zip(errs, sigs)):
                ax = axes[i, j]
                _shade_outages(ax, outages)
                ax.fill_between(t, -3 * nav[s], 3 * nav[s], color="0.85", lw=0, label="+-3 sigma")
                ax.plot(t, nav[e], lw=0.9, color="C0", label="error")
                ax.set_ylabel(f"{'ENU'[i]} {name}, {unit}", fontsize=8)
                ax.tick_params(labelsize=7)
            axes[-1, j].set_xlabel("t, s", fontsize=8)
        axes[0, 0].legend(fontsize=7, loc="upper left")
        inside = []
        for _, _, errs, sigs in blocks:
            for e, s in zip(errs, sigs):
                inside.append(np.mean(np.abs(nav[e]) <= 3 * nav[s]))
        page.plot(fig, "filter errors (blue) against the truth with the filter's own +-3 sigma (grey); "
                       "GNSS outages shaded red")
        page.p(f"share of epochs inside +-3 sigma, per component: {', '.join(f'{100 * v:.1f} %' for v in inside)}")
    if fi is not None and fi.has("t_s", "east_error_m", "north_error_m", "up_error_m"):
        fig = new_figure(11, 2.6)
        ax = fig.subplots()
        _shade_outages(ax, outages)
        for c, lab in (("east_error_m", "east"), ("north_error_m", "north"), ("up_error_m", "up")):
            ax.plot(fi["t_s"], fi[c], lw=0.9, label=lab)
        sig = run.metrics.get("free_inertial", {}).get("predicted_horizontal_sigma_final_m")
        if isinstance(sig, (int, float)):
            ax.plot([fi["t_s"][-1]] * 2, [-3 * sig, 3 * sig], "k_", ms=14, mew=2, label="predicted +-3 sigma at the end")
        ax.set_xlabel("t, s")
        ax.set_ylabel("error, m")
        ax.legend(fontsize=8)
        page.plot(fig, "free-inertial errors against the truth")
    segs = (run.metrics.get("filter") or {}).get("segments")
    if isinstance(segs, list) and segs and all(isinstance(s, dict) for s in segs):
        keys = [k for k in ("t_start_s", "t_end_s", "distance_m", "horizontal_error_final_m",
                            "horizontal_error_max_m", "drift_percent_of_distance") if k in segs[0]]
        page.p("GNSS outages seen by the filter (no pseudorange row used):")
        page.table([[f"{s.get(k):.4g}" if isinstance(s.get(k), (int, float)) else s.get(k, "") for k in keys]
                    for s in segs], header=[k.replace("_", " ") for k in keys])


def _section_track(run: RunFolder, page: Page, outages):
    truth = run.table("truth")
    if truth is None or not truth.has("t_s", "lat_deg", "lon_deg"):
        return
    page.h2("Track")
    lat, lon, t = truth["lat_deg"], truth["lon_deg"], truth["t_s"]
    est = _estimate_table(run)
    sc = _scenario(run)
    terrain = None
    if sc is not None and (sc.terrain is not None or sc.camera is not None or sc.radar_altimeter is not None):
        from oins.errors import OinsError
        from oins.terrain.tiles import TerrainModel

        try:  # the terrain seed is the scenario's, not the run's (runs over seeds fly over the same ground)
            terrain = TerrainModel.from_scenario(sc)
        except (OSError, OinsError) as exc:  # a DEM file that moved: the track is still worth drawing
            log.warning("report: no hill-shade (%s)", exc)
            terrain = None
    if terrain is not None:
        def xy(la, lo):
            x, y = terrain.geodetic_to_plane(np.radians(la), np.radians(lo))
            return np.asarray(x) / 1000.0, np.asarray(y) / 1000.0
        frame = "terrain plane (transverse Mercator), km"
    else:
        lat0, lon0 = float(lat[0]), float(lon[0])

        def xy(la, lo):
            r = 6371.0
            return (np.radians(lo - lon0) * r * math.cos(math.radians(lat0)), np.radians(la - lat0) * r)
        frame = "local east/north about the start, km"
    x, y = xy(lat, lon)
    fig = new_figure(8, 7)
    ax = fig.subplots()
    if terrain is not None:
        half_swath = 3.0
        x0, x1 = x.min() - half_swath, x.max() + half_swath
        y0, y1 = y.min() - half_swath, y.max() + half_swath
        span = max(x1 - x0, y1 - y0)
        n = HILLSHADE_CELLS
        gx, gy = np.meshgrid(np.linspace(x0, x1, max(8, int(n * (x1 - x0) / span))),
                             np.linspace(y0, y1, max(8, int(n * (y1 - y0) / span))))
        z = terrain.height_m(gx * 1000.0, gy * 1000.0)
        from matplotlib import colormaps
        from matplotlib.colors import LightSource

        dx = (x1 - x0) * 1000.0 / max(gx.shape[1] - 1, 1)
        dy = (y1 - y0) * 1000.0 / max(gx.shape[0] - 1, 1)
        from matplotlib.colors import Normalize

        lo, hi = float(np.min(z)), float(np.max(z))
        norm = Normalize(lo - 0.3 * (hi - lo + 1.0), hi + 0.1 * (hi - lo + 1.0))
        rgb = LightSource(azdeg=315, altdeg=45).shade(z, cmap=colormaps["terrain"], norm=norm, blend_mode="soft",
                                                      vert_exag=1.0, dx=dx, dy=dy)
        ax.imshow(rgb, extent=(x0, x1, y0, y1), origin="lower", interpolation="bilinear")
    ax.plot(x, y, color="white" if terrain is not None else "k", lw=2.4)
    ax.plot(x, y, color="C2", lw=1.2, label="truth")
    if est is not None:
        ex, ey = xy(est[1], est[2])
        ax.plot(ex, ey, color="C3", lw=0.8, ls="--", label=f"estimate ({est[3]})")
    for k, (a, b) in enumerate(outages):
        sel = (t >= a) & (t <= b)
        ax.plot(x[sel], y[sel], color=_OUTAGE_COLOUR, lw=3.5, label="GNSS outage" if k == 0 else None)
    rej = run.rejections()
    if rej is not None and len(rej):
        ax.plot(np.interp(rej["t_s"], t, x), np.interp(rej["t_s"], t, y), "x", color="m", ms=6,
                label=f"filter rejections ({len(rej)})")
    raim = run.raim_alarms()
    if len(raim):
        ax.plot(np.interp(raim, t, x), np.interp(raim, t, y), "^", color="y", mec="k", ms=6,
                label=f"RAIM alarms ({len(raim)})")
    ax.plot(x[:1], y[:1], "o", color="k", ms=5, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x, {frame}")
    ax.set_ylabel("y, km")
    ax.legend(fontsize=8, loc="best")
    page.plot(fig, "track over a hill-shade of the terrain, with GNSS outages and integrity events"
              if terrain is not None else "track (no terrain in this scenario), with GNSS outages and integrity events")
    if outages:
        page.p("GNSS outages (no satellite tracked): " + ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in outages))


def _estimate_table(run: RunFolder):
    """(t, lat_deg, lon_deg, source) of the run's estimate (nav.csv, else free_inertial.csv)."""
    for stem, src in (("nav", "filter"), ("free_inertial", "free inertial")):
        tab = run.table(stem)
        if tab is not None and tab.has("t_s", "lat_deg", "lon_deg") and len(tab):
            return tab["t_s"], tab["lat_deg"], tab["lon_deg"], src
    return None


def _scenario(run: RunFolder):
    from oins.errors import OinsError

    try:
        return run.scenario()
    except (OSError, ValueError, OinsError) as exc:  # a scenario.json of another version: go on without it
        log.warning("report: cannot read %s (%s)", run.path / "scenario.json", exc)
        return None


def _section_gnss(run: RunFolder, page: Page, outages):
    g = run.table("gnss")
    if g is None or not g.has("t_s", "system", "prn", "cn0_dbhz", "flags") or not len(g):
        return
    page.h2("Satellites")
    t, sysid, prn, cn0, flags = g["t_s"], g["system"].astype(int), g["prn"].astype(int), g["cn0_dbhz"], \
        g["flags"].astype(int)
    epochs = np.unique(t)
    fig = new_figure(11, 5.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _shade_outages(ax1, outages)
    tracked = (flags & 1) > 0
    for s in sorted(set(sysid)):
        n_view = np.array([np.sum((t == e) & (sysid == s)) for e in epochs]) if len(epochs) < 5000 else None
        n_trk = np.bincount(np.searchsorted(epochs, t[tracked & (sysid == s)]), minlength=len(epochs))
        name = _SYSTEM_NAME.get(s, str(s))
        if n_view is not None:
            ax1.plot(epochs, n_view, color=_SYSTEM_COLOUR.get(s), lw=0.8, ls=":", label=f"{name} in view")
        ax1.plot(epochs, n_trk, color=_SYSTEM_COLOUR.get(s), lw=1.3, label=f"{name} tracked")
    ax1.set_ylabel("satellites")
    ax1.legend(fontsize=8, ncol=4)
    _shade_outages(ax2, outages)
    for s in sorted(set(sysid)):
        sel = sysid == s
        ax2.scatter(t[sel], cn0[sel], s=1.5, color=_SYSTEM_COLOUR.get(s), label=_SYSTEM_NAME.get(s, str(s)),
                    rasterized=True)
    ax2.set_ylabel("C/N0, dB-Hz")
    ax2.set_xlabel("t, s")
    ax2.legend(fontsize=8, markerscale=6)
    truth = run.table("gnss_truth")
    if truth is not None and truth.has("t_s", "js_db") and np.any(np.abs(np.nan_to_num(truth["js_db"])) > 0):
        fig.subplots_adjust(right=1 - 0.7 / 11)
        ax3 = ax2.twinx()
        ax3.plot(truth["t_s"], truth["js_db"], color="k", lw=1.0, label="J/S")
        ax3.set_ylabel("jammer J/S, dB")
    page.plot(fig, "satellites in view and tracked, and C/N0 of every satellite above the mask")


def _section_filter(run: RunFolder, page: Page, outages):
    nav = run.table("nav")
    if nav is None or not nav.has("t_s") or not len(nav):
        return
    cols = [c for c in ("n_pr", "n_rate", "n_baro", "n_cam", "n_radalt", "n_rejected") if c in nav]
    has_nees = "nees" in nav
    if not cols and not has_nees:
        return
    page.h2("Filter measurements and consistency")
    fig = new_figure(11, 5.0 if has_nees else 2.8)
    axes = fig.subplots(2 if has_nees else 1, 1, sharex=True, squeeze=False)[:, 0]
    t = nav["t_s"]
    ax = axes[0]
    _shade_outages(ax, outages)
    for c in cols:
        ax.step(t, nav[c], where="post", lw=1.0, label=c.replace("n_", "rows: "))
    rej = run.rejections()
    if rej is not None and len(rej):
        ax.plot(rej["t_s"], np.zeros(len(rej)), "x", color="m", label="a rejected row")
    ax.set_ylabel("rows per epoch")
    ax.legend(fontsize=8, ncol=3)
    if has_nees:
        from scipy.stats import chi2

        whole = whole_nees(run.metrics)
        dof = whole[2] if whole else 9
        ax = axes[1]
        _shade_outages(ax, outages)
        ax.semilogy(t, np.maximum(nav["nees"], 1e-3), lw=0.8, label="NEES")
        lo, hi = chi2.ppf([0.025, 0.975], dof)
        ax.axhline(lo, color="k", ls="--", lw=0.8, label=f"chi-square {dof} dof, 95 %")
        ax.axhline(hi, color="k", ls="--", lw=0.8)
        ax.axhline(dof, color="k", lw=0.6, alpha=0.5)
        ax.set_ylabel("NEES")
        ax.legend(fontsize=8)
        inside = np.mean((nav["nees"] >= lo) & (nav["nees"] <= hi))
        page.plot(fig, "measurement rows per epoch, rejections, and the NEES with its chi-square bounds")
        page.p(f"NEES inside its 95 % chi-square interval at {100 * inside:.1f} % of the epochs (expected 95 % "
               "for a consistent filter)")
    else:
        axes[-1].set_xlabel("t, s")
        page.plot(fig, "measurement rows per epoch and rejections")


def _section_altimeters(run: RunFolder, page: Page, outages):
    baro, rad = run.table("baro"), run.table("radalt")
    have = [(baro, "h_baro_m", "h_true_m", "baro height error"), (rad, "range_m", "true_range_m",
                                                                  "radar altimeter range error")]
    have = [h for h in have if h[0] is not None and h[0].has("t_s", h[1], h[2]) and len(h[0])]
    if not have:
        return
    page.h2("Altimeters")
    fig = new_figure(11, 2.4 * len(have))
    axes = fig.subplots(len(have), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (tab, a, b, label) in zip(axes, have):
        ax.plot(tab["t_s"], tab[a] - tab[b], lw=0.7)
        ax.set_ylabel(f"{label}, m", fontsize=8)
    axes[-1].set_xlabel("t, s")
    page.plot(fig, "altimeter errors against the truth")


#: Columns of ``features`` the report reads (a row group at a time: the whole seed route's
#: table is 6 million rows).
_VISION_COLUMNS = ("t_s", "frame", "track_id", "u_px", "v_px", "n_obs", "match_err_px")
#: Match-error histogram bins, px (errors above the last edge are counted in the last bin).
_MATCH_ERR_BINS_PX = np.linspace(0.0, 3.0, 61)


def _section_vision(run: RunFolder, page: Page):
    blocks = run.blocks("features", _VISION_COLUMNS)
    if blocks is None:
        return
    previews = _preview_times(run)
    d = vision_digest(blocks, [(t, w) for _, _, t, w in previews])
    if d is None:
        return
    page.h2("Camera tracks")
    fig = new_figure(11, 2.8)
    ax = fig.subplots()
    ax.plot(d["t_frame"], d["tracked"], lw=1.0, label="tracked points")
    if d["new"] is not None:
        ax.plot(d["t_frame"], d["new"], lw=0.8, label="new this frame")
    ax.set_xlabel("t, s")
    ax.set_ylabel("points per frame")
    ax.legend(fontsize=8)
    page.plot(fig, "tracks per frame")
    if d["match_err_hist"] is not None:
        fig = new_figure(5.5, 2.8)
        ax = fig.subplots()
        ax.stairs(d["match_err_hist"], _MATCH_ERR_BINS_PX, fill=True, color="C0")
        ax.set_yscale("log")
        ax.set_xlabel("match error, px (clipped at 3)")
        ax.set_ylabel("matches")
        page.plot(fig, "match error against the true correspondence (evaluation only)")
    if d["near"] is not None:
        _frames_with_tracks(page, previews, d["near"])


def vision_digest(blocks, windows) -> dict | None:
    """What the report draws of the ``features`` log, read a block at a time.

    ``blocks``: :class:`~oins.scenarios.runfiles.Table` s of consecutive rows (a frame may be
    split between two); ``windows``: ``(t_s, span_s)`` of the preview frames. Returns None
    without rows (or without the needed columns), else ``t_frame`` (F,) s, ``tracked`` (F,)
    points per frame, ``new`` (F,) first observations per frame (None without ``n_obs``),
    ``match_err_hist`` (counts in :data:`_MATCH_ERR_BINS_PX`, None without errors) and ``near``:
    the rows (t_s, frame, track_id, u_px, v_px) with ``t_s`` in ``[t - span, t]`` of a window.
    """
    near_cols = ("t_s", "frame", "track_id", "u_px", "v_px")
    frames, first_t, counts, new, near = [], [], [], [], []
    hist = np.zeros(len(_MATCH_ERR_BINS_PX) - 1, np.int64)
    have_new = have_err = False
    for f in blocks:
        if not f.has(*near_cols):
            return None
        if not len(f):
            continue
        frame = f["frame"].astype(np.int64)
        k, i0, c = np.unique(frame, return_index=True, return_counts=True)
        frames.append(k)
        first_t.append(f["t_s"][i0])
        counts.append(c)
        if "n_obs" in f:
            have_new = True
            new.append(np.bincount(np.searchsorted(k, frame[f["n_obs"] <= 1]), minlength=len(k)))
        if "match_err_px" in f:
            e = f["match_err_px"]
            e = e[np.isfinite(e)]
            have_err = have_err or bool(len(e))
            hist += np.histogram(np.clip(e, 0.0, _MATCH_ERR_BINS_PX[-1]), _MATCH_ERR_BINS_PX)[0]
        t = f["t_s"]
        keep = np.zeros(len(f), bool)
        for t_img, span_s in windows:
            keep |= (t >= t_img - span_s) & (t <= t_img + 1e-6)
        if keep.any():
            near.append(f.data[keep][:, [f.columns.index(c) for c in near_cols]])
    if not frames:
        return None
    from oins.scenarios.runfiles import Table

    frames_u, inv = np.unique(np.concatenate(frames), return_inverse=True)  # a split frame: counts added
    t_frame = np.full(len(frames_u), np.inf)
    np.minimum.at(t_frame, inv, np.concatenate(first_t))
    return {
        "t_frame": t_frame,
        "tracked": np.bincount(inv, weights=np.concatenate(counts)).astype(np.int64),
        "new": np.bincount(inv, weights=np.concatenate(new)).astype(np.int64) if have_new else None,
        "match_err_hist": hist if have_err else None,
        "near": Table(near_cols, np.concatenate(near)) if near else None,
    }


def _preview_times(run: RunFolder) -> list[tuple[int, Path, float, float]]:
    """The preview frames the report draws: ``(render index, png, t_s, window_s)``, ``window_s``
    the span of their tracks' last :data:`TRACK_TAIL_FRAMES` frames."""
    previews = run.frames()
    m_render = run.metrics.get("render") or {}
    rate = (run.metrics.get("vision") or {}).get("frame_rate_hz") or m_render.get("frame_rate_hz")
    cam_rate = m_render.get("frame_rate_hz") or rate
    if not previews or not cam_rate or not rate:
        return []
    picks = previews if len(previews) <= MAX_FRAMES else [previews[i] for i in
                                                         np.linspace(0, len(previews) - 1, MAX_FRAMES).round().astype(int)]
    # the preview's time (render frame index at the camera's rate) -> the front end's frames
    return [(idx, path, idx / cam_rate, (TRACK_TAIL_FRAMES + 1) / rate) for idx, path in picks]


def _frames_with_tracks(page: Page, previews, f):
    """The preview frames with the tracks drawn; ``f``: the features rows near their times."""
    import cv2

    frame = f["frame"].astype(int)
    for idx, path, t_img, _ in previews:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            continue
        img = img[:, :, ::-1]
        ts = f["t_s"]
        k = np.argmin(np.abs(ts - t_img))
        if abs(ts[k] - t_img) > 1e-6:
            continue
        fk = frame[k]
        here = frame == fk
        ids = f["track_id"][here].astype(int)
        recent = (frame <= fk) & (frame > fk - TRACK_TAIL_FRAMES) & np.isin(f["track_id"].astype(int), ids)
        h, w = img.shape[:2]
        fig = new_figure(w / 100.0, h / 100.0, margins=False)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.imshow(img)
        tid, u, v, fr = f["track_id"][recent].astype(int), f["u_px"][recent], f["v_px"][recent], frame[recent]
        order = np.lexsort((fr, tid))
        tid, u, v = tid[order], u[order], v[order]
        splits = np.nonzero(np.diff(tid))[0] + 1
        from matplotlib.collections import LineCollection

        segs = [np.column_stack([a, b]) for a, b in zip(np.split(u, splits), np.split(v, splits)) if len(a) > 1]
        ax.add_collection(LineCollection(segs, colors="yellow", linewidths=1.0))
        ax.plot(f["u_px"][here], f["v_px"][here], "o", ms=2.5, mfc="none", mec="red", mew=0.8)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.axis("off")
        page.plot(fig, f"frame {idx} at t = {t_img:.1f} s: {int(here.sum())} tracked points (red) and their last "
                       f"{TRACK_TAIL_FRAMES} frames (yellow)", fmt="jpeg")


def _flatten(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, key + ".")
        elif isinstance(v, list) and len(v) > 12:
            yield key, f"[{len(v)} items]"
        else:
            yield key, v


def _section_metrics(run: RunFolder, page: Page):
    page.h2("All metrics")
    rows = []
    for k, v in _flatten({k: v for k, v in run.metrics.items() if k not in ("files", "timing")}):
        if isinstance(v, float):
            v = f"{v:.6g}"
        rows.append((k, v))
    page.table(rows, header=("metric", "value"))
    page.p("Wall-clock timings are in metrics.json (timing), not here: this page is the same for the same "
           "scenario and seed.")


PAGE_CSS = """body{font-family:sans-serif;max-width:1150px;margin:1em auto;color:#222}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}
figure{margin:0.6em 0}img.plot{max-width:100%;border:1px solid #eee}figcaption{font-size:12px;color:#555}
h2{border-bottom:1px solid #ddd;margin-top:1.4em}"""
# counts the plots that decoded (a headless browser reads it from the DOM; no external script)
PAGE_SCRIPT = """window.addEventListener('load',function(){var i=document.querySelectorAll('img.plot'),n=0;
for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)n++;}
document.body.setAttribute('data-plots-rendered',String(n));});"""


def build_report(run_dir: str | Path) -> tuple[str, int]:
    """The report page of a run folder: ``(html text, number of plots)``."""
    run = RunFolder(run_dir)
    m = run.metrics
    page = Page()
    outages = run.gnss_outages()
    title = f"oins run: {m.get('scenario', Path(run_dir).name)} (seed {m.get('seed', '?')})"
    _section_summary(run, page)
    for section in (_section_errors, _section_track, _section_gnss, _section_filter, _section_altimeters):
        section(run, page, outages)
    _section_vision(run, page)
    _section_metrics(run, page)
    return page.document(title), page.plots


def write_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write ``report.html`` of a run folder (into it unless ``out`` is given); returns its path."""
    run_dir = Path(run_dir)
    if not (run_dir / "metrics.json").is_file():
        from oins.errors import InputError

        raise InputError(f"{run_dir}: not a finished run (no metrics.json)")
    text, _ = build_report(run_dir)
    out = Path(out) if out is not None else run_dir / "report.html"
    io.write_text_atomic(out, text)
    return out
