"""Accuracy of the vision-aided filter through GNSS outages, per IMU grade, camera rows on/off,
and with every noise assumption wrong by a factor of 2 either way (issue 9's done-when).

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/accuracy.py                 # seed-male-jammed, 5 seeds
    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/accuracy.py --quick         # demo-outage, 3 seeds
    .venv/bin/python benchmarks/accuracy.py --from-campaigns mc/smj-tactical mc/smj-off  # `oins campaign` folders
    ... --grades tactical --seeds 5 --noise-scales 1,2,0.5 --no-camera-runs

For every run the outage segment of ``metrics.filter.segments`` gives the error at the end
of the outage as a share of the distance flown in it; free inertial (same IMU, same seed) is
taken over the same length of time from its own start. Frames are cached (the frame cache
of ``oins fly``), so seeds and grades render each frame once. Prints medians over seeds.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import numpy as np


def run_figures(out: Path, m: dict) -> dict:
    """The outage figures of one finished run folder ``out`` with its ``metrics.json`` ``m``."""
    f = m["filter"]
    # the scenario's outage is the longest stretch without a pseudorange row used; a filter that
    # lost GNSS after it (all rows gated out) has later, shorter segments: counted apart
    segs = f.get("segments") or []
    seg = max(segs, key=lambda g: g["t_end_s"] - g["t_start_s"]) if segs else None
    # free inertial over the same length of time as the outage, from its own start
    fi = np.genfromtxt(out / "free_inertial.csv", delimiter=",", names=True)
    out_len = (seg["t_end_s"] - seg["t_start_s"]) if seg else float("nan")
    k = int(np.searchsorted(fi["t_s"], out_len)) if seg else -1
    fi_err = float(np.hypot(fi["east_error_m"][k], fi["north_error_m"][k])) if seg else float("nan")
    return {
        "drift_pct": seg["drift_percent_of_distance"] if seg else float("nan"),
        "final_m": seg["horizontal_error_final_m"] if seg else float("nan"),
        "max_m": seg["horizontal_error_max_m"] if seg else float("nan"),
        "distance_m": seg["distance_m"] if seg else float("nan"),
        "fi_m": fi_err,
        "lost_gnss_after": len(segs) > 1,
        "nees": {k2: v["mean"] for k2, v in f["nees"].items()},
        "h95_m": f["horizontal_error_m"]["p95"],
        "wall_s": m["timing"]["wall_s"],
        "rtf": m["timing"]["realtime_factor"],
    }


def one_run(scenario: str, seed: int, overrides: list[str], out: Path, duration_s: float | None):
    from oins.scenarios.runner import fly
    from oins.scenarios.schema import load_scenario

    sc = load_scenario(scenario, overrides=overrides)
    return run_figures(out, fly(sc, out, seed=seed, duration_s=duration_s))


def print_header() -> None:
    print(f"{'grade':<11} {'camera':<6} {'noise x':>7} {'runs':>4} {'outage km':>9} {'end m':>8} {'drift %':>8} "
          f"{'max m':>8} {'free m':>9} {'ratio':>7} {'NEES pos/vel/att/all':>24} {'rt x':>6}")


def print_row(grade: str, cam: bool, k: float, rs: list[dict]) -> None:
    """One line of medians over the runs ``rs``."""
    med = {key: statistics.median(r[key] for r in rs)
           for key in ("drift_pct", "final_m", "max_m", "fi_m", "distance_m", "rtf")}
    nees = {key: statistics.median(r["nees"][key] for r in rs) for key in rs[0]["nees"]}
    ratio = med["fi_m"] / med["final_m"] if med["final_m"] > 0 else float("inf")
    ns = "/".join(f"{nees[x]:.1f}" for x in ("position", "velocity", "attitude", "all"))
    print(f"{grade:<11} {'on' if cam else 'off':<6} {k:>7.2g} {len(rs):>4} {med['distance_m'] / 1e3:>9.2f} "
          f"{med['final_m']:>8.1f} {med['drift_pct']:>8.3f} {med['max_m']:>8.1f} {med['fi_m']:>9.1f} "
          f"{ratio:>7.1f} {ns:>24} {med['rtf']:>6.2f}", flush=True)


def from_campaigns(folders: list[str]) -> int:
    """Summarize finished ``oins campaign`` folders, grouped by the runs' overrides (grade, camera, noise)."""
    import json

    groups: dict = {}
    for folder in folders:
        for mfile in sorted(Path(folder).glob("runs/seed_*/metrics.json")):
            m = json.loads(mfile.read_text())
            ov = dict(o.split("=", 1) for o in m.get("overrides", []))
            key = (ov.get("imu.grade", "(scenario)"), ov.get("filter.camera", "true") != "false",
                   float(ov.get("filter.noise_assumption_scale", 1)))
            r = run_figures(mfile.parent, m)
            groups.setdefault(key, []).append(r)
            print(f"{mfile.parent}: end {r['final_m']:.1f} m, drift {r['drift_pct']:.3f} %, max {r['max_m']:.1f} m, "
                  f"free {r['fi_m']:.0f} m, NEES " + "/".join(f"{v:.1f}" for v in r["nees"].values())
                  + f", {r['rtf']:.2f}x real time" + (", GNSS not re-admitted after the outage" if r["lost_gnss_after"]
                                                       else ""))
    print_header()
    for (grade, cam, k), rs in sorted(groups.items()):
        print_row(grade, cam, k, rs)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="seed-male-jammed")
    p.add_argument("--quick", action="store_true", help="demo-outage, 3 seeds, tactical (a few minutes)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--grades", default="navigation,tactical,mems")
    p.add_argument("--noise-scales", default="1", help="comma list of [filter] noise_assumption_scale values")
    p.add_argument("--no-camera-runs", action="store_true", help="also run with the camera rows switched off")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--from-campaigns", nargs="+", metavar="DIR",
                   help="only summarize finished `oins campaign` folders")
    a = p.parse_args(argv)
    if a.from_campaigns:
        return from_campaigns(a.from_campaigns)
    if a.quick:
        a.scenario, a.seeds, a.grades = "demo-outage", 3, "tactical"
    grades = a.grades.split(",")
    scales = [float(x) for x in a.noise_scales.split(",")]
    cams = [True, False] if a.no_camera_runs else [True]
    print(f"scenario {a.scenario}, seeds 0..{a.seeds - 1}, medians over seeds")
    print_header()
    with tempfile.TemporaryDirectory() as tmp:
        for grade in grades:
            for cam in cams:
                for k in scales:
                    ov = [f"imu.grade={grade}", f"filter.camera={'true' if cam else 'false'}",
                          f"filter.noise_assumption_scale={k}"]
                    rs = [one_run(a.scenario, s, ov, Path(tmp) / f"{grade}-{cam}-{k}-{s}", a.duration)
                          for s in range(a.seeds)]
                    print_row(grade, cam, k, rs)
    print("NEES: 3 dof per block, 9 for all (a consistent filter: about 3 and 9)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
