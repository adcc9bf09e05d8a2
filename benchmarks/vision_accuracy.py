"""Front-end accuracy on rendered frames: the Done-when figures of issue 6.

Demo route (4000 m, 110 km/h), 640x480 at 2 Hz, default terrain except ``lake_fraction``:
land (0), the demo's own terrain (0.06), water (1). Run::

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/vision_accuracy.py [--duration 20]
"""

from __future__ import annotations

import argparse
import tomllib
from importlib import resources

from oins.scenarios.schema import parse_scenario
from oins.scenarios.trajectory import generate
from oins.vision.frontend import run_scenario_frontend


def scenario(lake_fraction: float):
    data = tomllib.loads(resources.files("oins.scenarios").joinpath("builtin", "demo.toml").read_text())
    for k in ("imu", "gnss", "faults", "terrain", "camera", "vision"):
        data.pop(k, None)
    data["terrain"] = {"lake_fraction": lake_fraction}
    data["camera"] = {"width_px": 640, "height_px": 480, "frame_rate_hz": 2.0, "preview_frames": 0}
    return parse_scenario(data)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    print(f"{'terrain':>14s} {'frames':>6s} {'tracks/frame':>12s} {'min':>5s} {'matches':>8s} "
          f"{'within 1 px':>11s} {'wrong':>6s} {'median track err':>16s} {'p95':>6s}")
    for name, lf in (("land", 0.0), ("demo default", 0.06), ("water", 1.0)):
        sc = scenario(lf)
        m = run_scenario_frontend(sc, generate(sc.route.spec(), duration_s=a.duration)).metrics

        def f(x, spec):
            return format(x, spec) if x is not None else "-"

        prec = f(None if m["match_precision"] is None else 100 * m["match_precision"], ".2f")
        print(f"{name:>14s} {m['frames']:6d} {m['mean_tracks']:12.1f} {m['min_tracks']:5d} {m['matches']:8d} "
              f"{prec + ' %':>11s} {m['wrong_matches']:6d} {f(m['median_track_err_px'], '.3f') + ' px':>16s} "
              f"{f(m['p95_track_err_px'], '.2f'):>6s}")


if __name__ == "__main__":
    main()
