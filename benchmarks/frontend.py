"""Front-end speed: ms per frame for detect, describe, match, track at 640x480 and 1920x1280.

Frames are a procedural texture seen by a camera translating 2.3 px per frame (so the
work per frame is that of a real sequence: a few hundred tracked corners). Run::

    .venv/bin/python benchmarks/frontend.py [--frames 20]

Target on 2 cores: <= 15 ms per 640x480 frame (the whole tracker step).
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from oins.testing import make_texture
from oins.vision import harris
from oins.vision.matching import match, verify
from oins.vision.tracks import Tracker


def frames(w, h, n, rng):
    tex = make_texture(rng, (h + 200, w + 200 + int(2.3 * n) + 10))
    out = []
    for k in range(n):
        M = np.array([[1.0, 0, -(50 + 2.3 * k)], [0, 1, -(50 + 1.1 * k)]])
        out.append(cv2.warpAffine(tex, M, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT))
    return out


def bench(w, h, n):
    fr = frames(w, h, n, np.random.default_rng(0))
    tr = Tracker()
    if w > 1000:  # more cells at full resolution keep the point density similar
        tr = Tracker(detector=harris.HarrisParams(grid=(16, 11)))
    t = {"detect": 0.0, "describe": 0.0, "match": 0.0, "verify": 0.0, "track": 0.0}
    prev = None
    n_tracked = []
    for k, f in enumerate(fr):
        t0 = time.perf_counter()
        c = harris.detect(f, tr.detector)
        t1 = time.perf_counter()
        desc, keep = tr.describer.compute(f, c.uv)
        uv = c.uv[keep]
        t2 = time.perf_counter()
        if prev is not None:
            m = match(prev[1], desc, ratio=0.8, max_distance=64, pred_uv1=prev[0], uv2=uv, window_px=40.0)
            t3 = time.perf_counter()
            verify(prev[0][m.i1], uv[m.i2])
            t4 = time.perf_counter()
            t["match"] += t3 - t2
            t["verify"] += t4 - t3
        prev = (uv, desc)
        t5 = time.perf_counter()
        ft = tr.step(f, 0.5 * k)
        t["track"] += time.perf_counter() - t5
        t["detect"] += t1 - t0
        t["describe"] += t2 - t1
        n_tracked.append(int(ft.tracked.sum()))
    per = {k: 1e3 * v / (n if k in ("detect", "describe", "track") else n - 1) for k, v in t.items()}
    return per, float(np.mean(n_tracked[1:]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    a = ap.parse_args()
    cv2.setNumThreads(2)
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads, {a.frames} frames per size")
    print(f"{'size':>10s} {'detect':>8s} {'describe':>9s} {'match':>7s} {'ransac':>7s} {'tracker step':>13s} {'tracked':>8s}  (ms/frame)")
    for w, h in ((640, 480), (1920, 1280)):
        per, nt = bench(w, h, a.frames)
        print(f"{w}x{h:<5d} {per['detect']:8.2f} {per['describe']:9.2f} {per['match']:7.2f} {per['verify']:7.2f} "
              f"{per['track']:13.2f} {nt:8.0f}")


if __name__ == "__main__":
    main()
