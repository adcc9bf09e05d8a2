"""Reading a finished run folder: its tables, its metrics (read defensively), its events.

The report (:mod:`oins.scenarios.report`), the campaign aggregation
(:mod:`oins.scenarios.campaign`) and the command line's closing table read a run only
through this module, so that a run of any scenario (with or without camera, filter, GNSS)
and of older or newer metric layouts gives what it has and skips what it lacks.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from oins import io


def pick(metrics: dict, *paths: str) -> float | None:
    """The first finite number found at one of the dotted ``paths`` (``"filter.nees_mean"``), else None.

    A path may end at a dict holding ``mean`` or ``value`` (so a layout that grew a level,
    ``horizontal_error_m: {rmse, p95}``, is read by the same path list).
    """
    for path in paths:
        node: Any = metrics
        for key in path.split("."):
            node = node.get(key) if isinstance(node, dict) else None
            if node is None:
                break
        if isinstance(node, dict):
            node = node.get("mean", node.get("value"))
        if isinstance(node, bool) or not isinstance(node, (int, float)):
            continue
        if math.isfinite(node):
            return float(node)
    return None


@dataclass(frozen=True)
class Figure:
    """One of the main figures of a run: label, unit, the metric paths to try (newest layout first)."""

    key: str
    label: str
    unit: str
    paths: tuple[str, ...]


#: The main figures printed after ``oins fly``, shown first in the report and aggregated by
#: campaigns. Paths cover the filter's present layout and the planned one
#: (``horizontal_error_m: {rmse, p95, max, final}``, ``vertical_error_m``, ``nees``).
MAIN_FIGURES: tuple[Figure, ...] = (
    Figure("filter_horizontal_rms_m", "filter horizontal error, RMS", "m",
           ("filter.horizontal_error_m.rmse", "filter.horizontal_error_rms_m")),
    Figure("filter_horizontal_95_m", "filter horizontal error, 95 %", "m",
           ("filter.horizontal_error_m.p95", "filter.horizontal_error_95_m")),
    Figure("filter_horizontal_max_m", "filter horizontal error, max", "m",
           ("filter.horizontal_error_m.max", "filter.horizontal_error_max_m")),
    Figure("filter_horizontal_final_m", "filter horizontal error, final", "m",
           ("filter.horizontal_error_m.final", "filter.horizontal_error_final_m")),
    Figure("filter_vertical_95_m", "filter vertical error, 95 %", "m",
           ("filter.vertical_error_m.p95", "filter.vertical_error_95_m")),
    Figure("filter_velocity_rms_mps", "filter velocity error, RMS", "m/s",
           ("filter.velocity_error_m.rmse", "filter.velocity_error_mps.rmse", "filter.velocity_error_rms_mps")),
    Figure("filter_attitude_rms_deg", "filter attitude error, RMS", "deg",
           ("filter.attitude_error_deg.rmse", "filter.attitude_error_rms_deg")),
    Figure("filter_nees_mean", "filter NEES, mean", "",
           ("filter.nees.all", "filter.nees_mean", "filter.nees.mean")),
    Figure("free_inertial_horizontal_final_m", "free inertial horizontal error, final", "m",
           ("free_inertial.horizontal_error_final_m",)),
    Figure("spp_horizontal_95_m", "SPP horizontal error, 95 %", "m", ("gnss.spp_horizontal_error_95_m",)),
    Figure("vision_mean_tracks", "tracked points per frame", "", ("vision.mean_tracks",)),
    Figure("vision_match_precision", "match precision (< 1 px)", "", ("vision.match_precision",)),
    Figure("vision_median_track_err_px", "median track error", "px", ("vision.median_track_err_px",)),
)


def main_figures(metrics: dict) -> list[tuple[Figure, float]]:
    """The :data:`MAIN_FIGURES` that ``metrics`` holds, in order."""
    out = []
    for f in MAIN_FIGURES:
        v = pick(metrics, *f.paths)
        if v is not None:
            out.append((f, v))
    return out


def nees_entries(metrics: dict) -> list[tuple[str, float, int]]:
    """The filter's NEES figures as ``(name, mean, dof)``: ``nees_mean`` with ``nees_dof`` (one
    9-dof figure), or the blocks of a ``nees: {position, velocity, attitude, all}`` layout
    (numbers, 3 dof each, or dicts with ``mean`` and ``dof``)."""
    f = metrics.get("filter")
    if not isinstance(f, dict):
        return []
    out = []
    v = pick(f, "nees_mean")
    if v is not None:
        out.append(("nees", v, int(pick(f, "nees_dof") or 9)))
    blocks = f.get("nees")
    if isinstance(blocks, dict):
        for name, b in blocks.items():
            mean = pick({"x": b}, "x")
            if mean is None:
                continue
            dof = pick(b, "dof") if isinstance(b, dict) else None
            out.append((f"nees_{name}", mean, int(dof or 3)))
    return out


#: Names :func:`nees_entries` gives the whole 9-dof (position, velocity, attitude) NEES.
WHOLE_NEES = ("nees", "nees_all")


def whole_nees(metrics: dict) -> tuple[str, float, int] | None:
    """The 9-dof NEES entry of :func:`nees_entries`, or None."""
    return next((e for e in nees_entries(metrics) if e[0] in WHOLE_NEES), None)


def format_figure(value: float, unit: str) -> str:
    if unit in ("m", "m/s", "deg", "px") or abs(value) < 1e4:
        txt = f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    else:
        txt = f"{value:.0f}"
    return f"{txt} {unit}".strip()


def summary_table(metrics: dict) -> str:
    """A short aligned text table of a run's main figures (for the end of ``oins fly``)."""
    rows = [("duration", format_figure(metrics.get("duration_s", float("nan")), "s")),
            ("distance", format_figure(metrics.get("distance_m", float("nan")) / 1000.0, "km"))]
    wall = pick(metrics, "timing.wall_s")
    if wall is not None:
        rows.append(("wall time", f"{wall:.1f} s ({pick(metrics, 'timing.realtime_factor') or 0:.3g} x real time)"))
    rows += [(f.label, format_figure(v, f.unit)) for f, v in main_figures(metrics)]
    width = max(len(a) for a, _ in rows)
    return "\n".join(f"  {a:<{width}s}  {b}" for a, b in rows)


class RunFolder:
    """A finished (or partial) run folder: ``metrics.json`` and the tables its stages wrote.

    ``table(stem)`` returns a :class:`Table` (columns by name) or None when the run has no
    such file (``.parquet`` or ``.csv``); tables are read once.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._tables: dict[str, Table | None] = {}
        try:
            self.metrics: dict = json.loads((self.path / "metrics.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            self.metrics = {}

    def table(self, stem: str) -> "Table | None":
        if stem not in self._tables:
            p = io.table_path(self.path / stem)
            if p is None:
                self._tables[stem] = None
            else:
                cols, data = io.read_table(p)
                self._tables[stem] = Table(cols, data)
        return self._tables[stem]

    def blocks(self, stem: str, columns: Sequence[str]) -> "Iterator[Table] | None":
        """The log table ``stem`` a block at a time (a :class:`Table` per Parquet row group, so a
        big log is read in bounded memory), with those of ``columns`` it has; None without it."""
        p = io.table_path(self.path / stem)
        if p is None:
            return None
        have = io.table_columns(p)
        pick = [c for c in columns if c in have]
        return (Table(cols, data) for cols, data in io.iter_table(p, pick))

    def scenario(self):
        """The run's scenario (``scenario.json``, written by the outputs stage), or None."""
        from oins.scenarios.schema import parse_scenario

        p = self.path / "scenario.json"
        if not p.is_file():
            return None
        return parse_scenario(json.loads(p.read_text(encoding="utf-8")), str(p))

    def frames(self) -> list[tuple[int, Path]]:
        """Preview frames ``(index, path)`` in ``frames/``, by index."""
        out = []
        for p in sorted((self.path / "frames").glob("frame_*.png")):
            try:
                out.append((int(p.stem.split("_")[1]), p))
            except (IndexError, ValueError):
                continue
        return out

    def gnss_outages(self) -> list[tuple[float, float]]:
        """Stretches ``(t_start_s, t_end_s)`` of GNSS epochs with no satellite tracked."""
        g = self.table("gnss_truth")
        if g is None or "n_tracked_gps" not in g:
            return []
        n = g["n_tracked_gps"] + (g["n_tracked_glonass"] if "n_tracked_glonass" in g else 0.0)
        return stretches(g["t_s"], n == 0)

    def rejections(self) -> "Table | None":
        """Rows of ``filter_rejections.csv`` (``t_s, kind, system, prn, w``), or None."""
        return self.table("filter_rejections")

    def raim_alarms(self) -> np.ndarray:
        """Times (s) of SPP epochs with a RAIM alarm."""
        s = self.table("spp")
        if s is None or "raim_alarm" not in s:
            return np.zeros(0)
        return s["t_s"][s["raim_alarm"] > 0]


def stretches(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Runs of consecutive ``True`` in ``mask`` as ``(t_first, t_last)``."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends)]


class Table:
    """Columns of a log table by name: ``t["t_s"]`` is a (rows,) float array."""

    def __init__(self, columns: Iterable[str], data: np.ndarray):
        self.columns = list(columns)
        self.data = np.asarray(data, float).reshape(-1, len(self.columns)) if self.columns else np.zeros((0, 0))

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    def __len__(self) -> int:
        return len(self.data)

    def has(self, *names: str) -> bool:
        return all(n in self.columns for n in names)
