"""Attitude consistency in time windows: per-axis mean ``z^2 = (error / sigma)^2`` of a run's
``nav.csv`` (or the mean over a campaign's runs), window by window.

A whole-run NEES can sit inside its bounds while the attitude is overconfident after a turn
(the heading's error frozen by the camera rows while its sigma says it is known): this prints
the mean z^2 of east / north / up attitude and the attitude NEES in each window, for runs or
campaign folders (``C/runs/seed_*/nav.csv``). With consistent estimates each z^2 is about 1
(the up axis is the heading), but the errors of one run are strongly correlated in time, so
a window of one run is about one sample: compare means over seeds.

Run::

    .venv/bin/python benchmarks/attitude_windows.py RUN_OR_CAMPAIGN [...] [--windows 0-135,135-170,170-297]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

AXES = (("err_phi_e_deg", "sigma_phi_e_deg"), ("err_phi_n_deg", "sigma_phi_n_deg"),
        ("err_phi_u_deg", "sigma_phi_u_deg"))


def nav_files(folder: Path) -> list[Path]:
    """The ``nav.csv`` of a run folder, or those of a campaign's runs."""
    if (folder / "nav.csv").is_file():
        return [folder / "nav.csv"]
    return sorted(folder.glob("runs/seed_*/nav.csv"))


def window_z2(nav: Path, windows: list[tuple[float, float]]) -> np.ndarray:
    """(W, 4): mean z^2 east, north, up and mean attitude NEES of ``nav`` in each window (NaN if empty)."""
    with open(nav) as f:
        head = f.readline().strip().split(",")
    need = ["t_s", "nees_attitude"] + [c for pair in AXES for c in pair]
    missing = [c for c in need if c not in head]
    if missing:
        raise ValueError(f"{nav}: no column(s) {', '.join(missing)}")
    d = np.genfromtxt(nav, delimiter=",", skip_header=1, usecols=[head.index(c) for c in need])
    d = d.reshape(-1, len(need))
    t = d[:, 0]
    out = np.full((len(windows), 4), np.nan)
    for w, (lo, hi) in enumerate(windows):
        m = (t >= lo) & (t < hi)
        if m.any():
            out[w, :3] = [np.mean((d[m, 2 + 2 * a] / d[m, 3 + 2 * a]) ** 2) for a in range(3)]
            out[w, 3] = np.mean(d[m, 1])
    return out


def parse_windows(text: str) -> list[tuple[float, float]]:
    """``"0-135,135-170"`` -> [(0, 135), (135, 170)]; ValueError on a bad window."""
    out = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        a, b = float(lo), float(hi) if sep else float("nan")
        if not (np.isfinite(a) and np.isfinite(b) and b > a):
            raise ValueError(f"--windows {text}: expected LO-HI pairs in s with HI > LO, got {part!r}")
        out.append((a, b))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", type=Path, nargs="+", help="run folders or campaign folders")
    ap.add_argument("--windows", default="0-135,135-170,170-230,230-297", help="time windows, s")
    a = ap.parse_args(argv)
    try:
        windows = parse_windows(a.windows)
    except ValueError as exc:
        ap.error(str(exc))
    files = {f: nav_files(f) for f in a.folders}
    empty = [str(f) for f, v in files.items() if not v]
    if empty:
        ap.error(f"no nav.csv in {', '.join(empty)} (a run folder or a campaign's runs/seed_*/)")
    try:
        z = {f: np.array([window_z2(n, windows) for n in v]) for f, v in files.items()}
    except ValueError as exc:
        ap.error(str(exc))
    print(f"{'folder':40s} {'runs':>4s} {'window s':>10s} {'z2 east':>8s} {'z2 north':>8s} {'z2 up':>8s} "
          f"{'NEES att':>8s}")
    for f, arr in z.items():
        for w, (lo, hi) in enumerate(windows):
            m = np.nanmean(arr[:, w, :], axis=0) if np.isfinite(arr[:, w, :]).any() else np.full(4, np.nan)
            print(f"{str(f)[-40:]:40s} {len(arr):4d} {f'{lo:g}-{hi:g}':>10s} {m[0]:8.2f} {m[1]:8.2f} {m[2]:8.2f} "
                  f"{m[3]:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
