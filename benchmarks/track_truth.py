"""How a track's ray-cast hits scatter about the point it follows: the figures behind the
landmark truth of ``oins.scenarios.mapping`` (the mean of the hits, not the first frame's).

Usage::

    .venv/bin/python benchmarks/track_truth.py RUN_DIR [--min-frames 20] [--long-frames 100]

From a finished run's ``features.parquet`` (its ``true_*`` columns: each measured pixel ray cast
from the true pose, scoring data only), for the tracks hit in at least ``--min-frames`` frames:
the rms horizontal scatter of a track's hits about their mean (median and 95th percentile over
tracks) and the distance of the first frame's hit from that mean; for the tracks of at least
``--long-frames`` frames, the autocorrelation of the hits' horizontal offsets at lags of 1-80
frames (how far the front end's pixel error is from white).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def _tracks(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    starts = np.r_[0, np.flatnonzero(np.diff(ids)) + 1]
    return starts, np.r_[starts[1:], len(ids)]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("--min-frames", type=int, default=20)
    p.add_argument("--long-frames", type=int, default=100)
    a = p.parse_args()
    from oins import io

    path = io.table_path(Path(a.run) / "features")
    need = ("t_s", "track_id", "true_hit", "true_x_e_m", "true_y_e_m", "true_z_e_m")
    if path is None:
        print(f"benchmarks/track_truth.py: {Path(a.run) / 'features.parquet'}: missing", file=sys.stderr)
        return 2
    cols, f = io.read_table(path, columns=need)
    if set(cols) != set(need):
        print(f"benchmarks/track_truth.py: {path}: needs the columns {list(need)}", file=sys.stderr)
        return 2
    f = f[:, [cols.index(c) for c in need]]
    f = f[f[:, 2] > 0]
    f = f[np.lexsort((f[:, 0], f[:, 1]))]
    X = f[:, 3:6]
    up = X.mean(axis=0) / np.linalg.norm(X.mean(axis=0))  # the local vertical (the route's mean)
    e1 = np.cross([0.0, 0.0, 1.0], up)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    starts, ends = _tracks(f[:, 1].astype(np.int64))
    spread, birth = [], []
    lags = (1, 2, 5, 10, 20, 40, 80)
    acc = {k: [0.0, 0] for k in lags}
    var = [0.0, 0]
    for s, e in zip(starts, ends):
        if e - s < a.min_frames:
            continue
        D = X[s:e] - X[s:e].mean(axis=0)
        D = np.column_stack([D @ e1, D @ e2])
        spread.append(np.sqrt(np.mean(np.sum(D**2, axis=1))))
        birth.append(np.linalg.norm(D[0]))
        if e - s >= a.long_frames:
            var[0] += float(np.sum(D**2))
            var[1] += len(D)
            for k in lags:
                acc[k][0] += float(np.sum(D[k:] * D[:-k]))
                acc[k][1] += len(D) - k
    if not spread:
        print(f"benchmarks/track_truth.py: no track of {a.min_frames} frames with hits", file=sys.stderr)
        return 2
    print(f"{a.run}: {len(spread)} tracks of >= {a.min_frames} frames")
    print(f"  rms horizontal scatter of a track's hits about their mean: median {np.median(spread):.2f} m, "
          f"95 % {np.percentile(spread, 95):.2f} m")
    print(f"  first frame's hit from that mean: median {np.median(birth):.2f} m, 95 % {np.percentile(birth, 95):.2f} m")
    if var[1]:
        v = var[0] / var[1]
        ac = "  ".join(f"{k}: {acc[k][0] / acc[k][1] / v:.2f}" for k in lags if acc[k][1])
        print(f"  tracks of >= {a.long_frames} frames: rms offset per axis {np.sqrt(v / 2):.2f} m; "
              f"autocorrelation at lag (frames) {ac}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
