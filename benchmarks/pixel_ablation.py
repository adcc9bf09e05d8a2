"""Pixel-error ablation: a copy of a finished run whose tracked pixels carry only a chosen part
of the front end's errors.

Which part of the tracker's pixel errors makes the filter overconfident? The run's
``features.parquet`` logs, for every tracked pixel, the point of the rendered mesh its ray hits
under the TRUE pose (``true_*`` columns, for scoring only). A track's *ground point* is the mean
of its hits; its *ideal pixel* in a frame is that point projected with the true camera pose;
the tracker's error is ``e = measured - ideal``, split into the track's constant part ``ebar``
(its mean over the track) and the rest ``c = e - ebar``. The copy's pixels are the ideal ones
plus, by ``--mode``:

* ``same``: ``e`` (the run as flown, to check the split: it replays to the same figures);
* ``white``: white noise of ``--sigma`` px instead of ``e`` (the filter's own model);
* ``trackmean``: ``ebar`` only (a constant offset per track);
* ``centred``: ``c`` only (what varies along the track);
* ``shuffle``: the ``c`` of each frame dealt out at random to that frame's tracks (the same
  errors, frame by frame, but no longer tied to their tracks over time);
* ``clip``: ``c`` where ``|c| <= --threshold`` px, white noise of ``--sigma`` px elsewhere;
* ``tail``: ``c`` where ``|c| > --threshold`` px, white noise of ``--sigma`` px elsewhere.

Rows whose ray missed the mesh keep their pixels. Everything else of the run is copied
unchanged, so ``oins replay COPY [--set ...]`` feeds the filter the same tracks, lengths and
times with another error. The estimator still assumes its ``[filter] pixel_sigma_px``.

Run::

    .venv/bin/python benchmarks/pixel_ablation.py RUN --mode centred --out COPY
    oins replay COPY --out COPY/replay
    .venv/bin/python benchmarks/attitude_windows.py COPY/replay

Prints the rms of the error parts over the rows.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MODES = ("same", "white", "trackmean", "centred", "shuffle", "clip", "tail")


def ideal_pixels(features: dict[str, np.ndarray], truth, camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ideal (N, 2) px, track index (N,) into the unique track ids, hit (N,) bool) of a
    features log (``features``: column -> (N,) array) under the true poses of ``truth``
    through the true ``camera`` (:class:`oins.render.camera.PinholeCamera`)."""
    from oins.render.pose import camera_pose, world_to_pixel

    tid = features["track_id"].astype(np.int64)
    hit = features["true_hit"] > 0
    P = np.column_stack([features["true_x_e_m"], features["true_y_e_m"], features["true_z_e_m"]])
    _, inv = np.unique(tid, return_inverse=True)
    S = np.zeros((inv.max() + 1 if len(inv) else 0, 3))
    n = np.zeros(len(S))
    np.add.at(S, inv[hit], P[hit])
    np.add.at(n, inv[hit], 1.0)
    ground = S / np.maximum(n, 1.0)[:, None]
    ideal = np.full((len(tid), 2), np.nan)
    t = features["t_s"]
    for ts in np.unique(t):
        m = t == ts
        pos, C_ec = camera_pose(truth, float(ts), camera)
        ideal[m] = world_to_pixel(ground[inv[m]], pos, C_ec, camera)[0]
    return ideal, inv, hit & (n[inv] > 0) & np.isfinite(ideal).all(axis=1)


def split_errors(e: np.ndarray, inv: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ebar, c) (N, 2): each track's mean error over its rows ``ok`` and the rest."""
    S = np.zeros((inv.max() + 1 if len(inv) else 0, 2))
    n = np.zeros(len(S))
    np.add.at(S, inv[ok], e[ok])
    np.add.at(n, inv[ok], 1.0)
    ebar = (S / np.maximum(n, 1.0)[:, None])[inv]
    return ebar, e - ebar


def ablate(uv: np.ndarray, ideal: np.ndarray, inv: np.ndarray, ok: np.ndarray, mode: str, sigma_px: float,
           threshold_px: float, rng: np.random.Generator, frame: np.ndarray | None = None
           ) -> tuple[np.ndarray, dict[str, float]]:
    """New pixels (N, 2) for ``mode`` (module docstring) and the rms px of the error parts
    (``frame`` (N,): the rows' frame numbers, for ``shuffle``)."""
    e = uv - ideal
    ebar, c = split_errors(e, inv, ok)
    rms = lambda a: float(np.sqrt(np.mean(np.sum(a[ok] ** 2, axis=1)))) if ok.any() else 0.0  # noqa: E731
    parts = {"error": rms(e), "track_constant": rms(ebar), "along_track": rms(c)}
    white = ideal + sigma_px * rng.standard_normal(ideal.shape)
    new = uv.copy()
    if mode == "same":
        new[ok] = ideal[ok] + e[ok]
    elif mode == "white":
        new[ok] = white[ok]
    elif mode == "trackmean":
        new[ok] = ideal[ok] + ebar[ok]
    elif mode == "centred":
        new[ok] = ideal[ok] + c[ok]
    elif mode == "shuffle":
        for k in np.unique(frame[ok]):
            rows = np.flatnonzero(ok & (frame == k))
            new[rows] = ideal[rows] + c[rng.permutation(rows)]
    else:
        big = np.hypot(c[:, 0], c[:, 1]) > threshold_px
        keep = ok & (~big if mode == "clip" else big)
        new[ok] = white[ok]
        new[keep] = ideal[keep] + c[keep]
        parts["share_above_threshold"] = float(np.mean(big[ok])) if ok.any() else 0.0
    return new, parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="finished run folder with features.parquet (its true_* columns)")
    ap.add_argument("--mode", required=True, choices=MODES)
    ap.add_argument("--sigma", type=float, default=0.16, help="white noise, px (white, clip, tail)")
    ap.add_argument("--threshold", type=float, default=0.5, help="split of |c|, px (clip, tail)")
    ap.add_argument("--seed", type=int, default=1, help="of the white noise")
    ap.add_argument("--out", type=Path, required=True, help="folder of the copy (must not exist)")
    ap.add_argument("--accept-terrain-change", action="store_true",
                    help="a run flown with other terrain or render code (as oins replay)")
    a = ap.parse_args(argv)
    if not (np.isfinite(a.sigma) and a.sigma >= 0 and np.isfinite(a.threshold) and a.threshold >= 0):
        ap.error(f"--sigma {a.sigma} / --threshold {a.threshold}: expected finite values >= 0")
    src = a.run / "features.parquet"
    if not src.is_file() or not (a.run / "metrics.json").is_file():
        ap.error(f"{a.run}: not a finished run folder with features.parquet")
    if a.out.exists():
        ap.error(f"--out {a.out}: exists; give a new folder")
    from oins.errors import OinsError
    from oins.render.camera import PinholeCamera
    from oins.scenarios.replay import open_run, scoring_truth

    try:
        rr = open_run(a.run, accept_terrain_change=a.accept_terrain_change)
    except OinsError as exc:
        ap.error(str(exc))
    table = pq.read_table(src)
    need = ("t_s", "frame", "track_id", "u_px", "v_px", "true_hit", "true_x_e_m", "true_y_e_m", "true_z_e_m")
    missing = [c for c in need if c not in table.column_names]
    if missing:
        ap.error(f"{src}: no column(s) {', '.join(missing)}")
    cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in need}
    ideal, inv, ok = ideal_pixels(cols, scoring_truth(rr), PinholeCamera.from_config(rr.scenario.camera))
    uv = np.column_stack([cols["u_px"], cols["v_px"]]).astype(float)
    new, parts = ablate(uv, ideal, inv, ok, a.mode, a.sigma, a.threshold, np.random.default_rng(a.seed),
                        frame=cols["frame"])
    a.out.mkdir(parents=True)
    for f in sorted(a.run.iterdir()):
        if f.is_file() and f.name != "features.parquet":
            shutil.copy2(f, a.out / f.name)
    for j, name in enumerate(("u_px", "v_px")):
        i = table.column_names.index(name)
        table = table.set_column(i, table.schema.field(i), pa.array(new[:, j], type=table.schema.field(i).type))
    pq.write_table(table, a.out / "features.parquet")
    print(f"wrote {a.out} (a copy of {a.run}'s files, not its sub-folders), pixels = ideal + {a.mode}; "
          f"{int(ok.sum())} of {len(ok)} rows rebuilt; rms px: "
          + ", ".join(f"{k} {v:.3f}" for k, v in parts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
