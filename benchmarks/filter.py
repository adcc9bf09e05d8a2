"""Tightly coupled filter benchmark: accuracy against SPP and free inertial, NEES, outage coasting,
and the filter's real-time factor (flight time / filter wall time).

Run: ``.venv/bin/python benchmarks/filter.py`` (about a minute on 2 cores; ``--seeds`` and
``--male-minutes`` to change the work).

Cases: the demo (tactical IMU, nominal GPS + GLONASS, baro) over several seeds; the first
minutes of seed-male with the same sensors; the built-in gnss-jamming scenario with the
demo's [imu], [baro] and [filter] (jammer from 60 s, total loss from about 145 s to 265 s).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from oins.fusion.filter_config import FilterConfig
from oins.fusion.scoring import errors_against_truth
from oins.scenarios.runner import STAGES, RunContext
from oins.scenarios.schema import load_scenario

PIPE = ("truth", "baro", "inertial", "gnss", "filter")


def fly(sc, seed, duration_s, out):
    ctx = RunContext(scenario=sc, seed=seed, out_dir=Path(out), duration_s=duration_s)
    stage_s = {}
    for name, stage in STAGES:
        if name in PIPE:
            t0 = time.perf_counter()
            stage(ctx)
            stage_s[name] = time.perf_counter() - t0
    return ctx, stage_s


def strip(sc, **update):
    return sc.model_copy(update={"terrain": None, "camera": None, "radar_altimeter": None, "vision": None, **update})


def row(label, ctx, stage_s):
    f, g, fi = ctx.metrics["filter"], ctx.metrics["gnss"], ctx.metrics["free_inertial"]
    dur = ctx.metrics["duration_s"]
    print(f"{label:<24} {f['horizontal_error_m']['rmse']:7.2f} {f['horizontal_error_m']['p95']:7.2f} "
          f"{g['spp_horizontal_error_95_m']:7.2f} {fi['horizontal_error_max_m']:8.1f} {f['vertical_error_m']['p95']:6.2f} "
          f"{f['velocity_error_mps']['rmse']:7.3f} {f['attitude_error_deg']['rmse']:7.3f} {f['nees']['all']['mean']:6.1f} "
          f"{sum(r['rejected'] for r in f['rows'].values()):4d} {dur / stage_s['filter']:7.0f}")
    return f


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="7,1,2,3", help="demo seeds")
    ap.add_argument("--male-minutes", type=float, default=10.0, help="seed-male span, min (0: skip)")
    args = ap.parse_args(argv)
    demo = load_scenario("demo")
    cfg = demo.filter or FilterConfig()
    print("case                      h_rms   h_95  spp_95  free_max   v_95  v_rms  att_rms  NEES  rej  RT-factor")
    print("                              m      m      m        m      m    m/s     deg   (9)        x real time")
    with tempfile.TemporaryDirectory() as tmp:
        nees = []
        for s in (int(x) for x in args.seeds.split(",")):
            ctx, st = fly(strip(demo, filter=cfg), s, None, f"{tmp}/demo{s}")
            nees.append(row(f"demo seed {s}", ctx, st)["nees"]["all"]["mean"])
        print(f"demo mean NEES over {len(nees)} seeds: {np.mean(nees):.1f} (9 dof)")
        if args.male_minutes > 0:
            male = strip(load_scenario("seed-male"), filter=cfg, imu=demo.imu, gnss=demo.gnss, baro=demo.baro)
            ctx, st = fly(male, male.seed, args.male_minutes * 60.0, f"{tmp}/male")
            row(f"seed-male {args.male_minutes:g} min", ctx, st)
        jam = strip(load_scenario("gnss-jamming"), filter=cfg, imu=demo.imu, baro=demo.baro)
        ctx, st = fly(jam, jam.seed, None, f"{tmp}/jam")
        row("gnss-jamming", ctx, st)
        res = ctx.products["filter"]
        out = np.flatnonzero(res.n_used[:, 0] == 0)
        if out.size:
            a, b = out[0] - 1, out[-1]
            err = errors_against_truth(res.solution, ctx.truth, stride=100)["horizontal_m"]
            free = ctx.products["free_inertial"]
            ferr = errors_against_truth(free, ctx.truth)["horizontal_m"]
            fa, fb = (int(np.argmin(np.abs(free.t_s - res.solution.t_s[i]))) for i in (a, b))
            print(f"gnss-jamming total outage {res.solution.t_s[a]:.0f}-{res.solution.t_s[b]:.0f} s: filter error "
                  f"{err[a]:.1f} -> {err[b]:.1f} m (1-sigma {np.hypot(*res.sigma[b, :2]):.1f} m), free inertial "
                  f"{ferr[fa]:.1f} -> {ferr[fb]:.1f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
