"""Frame cache cost: ms per frame rendered without a cache, rendered and stored (a miss), read
back (a hit), with and without depth, and the bytes per frame, on a scenario's camera.

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/frame_cache.py [--scenario seed-male] [--frames 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

from oins.render.cache import FrameCache  # noqa: E402
from oins.render.renderer import ScenarioRenderer  # noqa: E402
from oins.scenarios.schema import load_scenario  # noqa: E402
from oins.scenarios.trajectory import generate  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="seed-male")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--set", action="append", default=[], help="scenario overrides (section.key=value)")
    a = ap.parse_args(argv)
    sc = load_scenario(a.scenario, a.set)
    spec = dataclasses.replace(sc.route.spec(), time_step_s=0.1)
    rate = sc.camera.frame_rate_hz if sc.camera else 2.0
    truth = generate(spec, duration_s=a.frames / rate + 1.0)
    times = [k / rate for k in range(a.frames)]
    with tempfile.TemporaryDirectory() as tmp:
        r = ScenarioRenderer(sc)
        try:
            for t in times:  # build the tiles first: the figures below are per frame, tiles excluded
                r.render_time(truth, t)
            rows = []
            t0 = time.perf_counter()
            for t in times:
                r.render_time(truth, t)
            rows.append(("render, no cache", time.perf_counter() - t0, None))
            for depth in (False, True):
                folder = Path(tmp) / f"d{int(depth)}"
                r.frame_cache = FrameCache(folder)
                t0 = time.perf_counter()
                for t in times:
                    r.render_time(truth, t, depth=depth)
                miss = time.perf_counter() - t0
                t0 = time.perf_counter()
                for t in times:
                    r.render_time(truth, t, depth=depth)
                hit = time.perf_counter() - t0
                size = sum(p.stat().st_size for p in folder.rglob("*.npz")) / len(times)
                label = "with depth" if depth else "colour only"
                rows.append((f"miss (render + store), {label}", miss, size))
                rows.append((f"hit (read), {label}", hit, None))
        finally:
            r.close()
    cam = r.camera
    print(f"{a.scenario}: {cam.width_px}x{cam.height_px}, {len(times)} frames, 2 shared cores")
    for label, s, size in rows:
        extra = f"   {size / 1e3:7.0f} kB/frame" if size is not None else ""
        print(f"  {label:<36} {1e3 * s / len(times):7.1f} ms/frame{extra}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
