"""Jamming-coast statistics of the filter over many seeds (the pilot of the bounds in
``tests/fusion/test_filter.py``: ``test_coast_*``).

Run::

    .venv/bin/python benchmarks/filter_coast.py [--seeds 201-240] [--duration 260] [--budget matched|datasheet]

The demo (tactical IMU, GPS + GLONASS, baro) with the gnss-jamming scenario's jammer from
170 s (total loss from about 182 s) flown to ``--duration``; the receiver's error budget
matched to the simulated errors (the tests' case) or its datasheet defaults. Prints per seed
the outage, the filter's horizontal error and 1-sigma at its end, the horizontal NEES
(2 dof), the free-inertial horizontal drift over the outage and the ratio of the two; then
the sum of the NEES against its chi-square(2 N) 0.05 % / 99.95 % bounds, the ratio's median,
quantiles and how many seeds exceed the tests' bound, and the wall time per seed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import stats

from oins.fusion.filter_config import FilterConfig
from oins.scenarios.runner import STAGES, RunContext
from oins.scenarios.schema import load_scenario
from oins.sensors.gnss.config import GnssJammingFault
from oins.sensors.gnss.error_budget import simulation_matched_keys
from oins.testing import outage_figures

RATIO_BOUND = 0.25  #: COAST_MEDIAN_RATIO of tests/fusion/test_filter.py


def seeds_arg(text: str) -> list[int]:
    """``"201-240"`` or ``"7,1,2"`` -> list of seeds."""
    if "-" in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("201-240"))
    ap.add_argument("--duration", type=float, default=260.0, help="run length, s")
    ap.add_argument("--budget", choices=("matched", "datasheet"), default="matched",
                    help="the receiver's error budget: matched to the simulation, or its datasheet defaults")
    a = ap.parse_args()
    sc = load_scenario("demo")
    gnss = sc.gnss.model_copy(update=simulation_matched_keys(sc.gnss)) if a.budget == "matched" else sc.gnss
    jam = GnssJammingFault(kind="gnss_jamming", start_s=170.0, end_s=300.0, ramp_end_s=190.0, js_start_db=10.0,
                           js_end_db=50.0)
    sc = sc.model_copy(update={"filter": FilterConfig(), "terrain": None, "camera": None, "radar_altimeter": None,
                               "vision": None, "gnss": gnss, "faults": [jam]})
    with tempfile.TemporaryDirectory() as tmp:
        base = RunContext(scenario=sc, seed=sc.seed, out_dir=Path(tmp), duration_s=a.duration)
        dict(STAGES)["truth"](base)
        rows = []
        t0 = time.perf_counter()
        for seed in a.seeds:
            ctx = RunContext(scenario=sc, seed=seed, out_dir=Path(tmp), duration_s=a.duration, truth=base.truth)
            ctx.products["truth_fine"] = base.products["truth_fine"]
            for name, stage in STAGES:
                if name in ("baro", "inertial", "gnss", "filter"):
                    stage(ctx)
            f = outage_figures(ctx)
            e = f["err_en_m"]
            f.update(err=float(np.hypot(*e)), nees=float(e @ np.linalg.solve(f["P_en_m2"], e)), drift=f["free_drift_m"])
            rows.append(f)
            print(f"seed {seed:4d}: outage {f['t_start_s']:.0f}-{f['t_end_s']:.0f} s, error {f['err']:6.2f} m "
                  f"(1-sigma {f['sigma_end_m']:5.2f} m), NEES {f['nees']:5.2f}, free-inertial drift {f['drift']:6.1f} m, "
                  f"ratio {f['err'] / f['drift']:.3f}", flush=True)
        wall = (time.perf_counter() - t0) / len(a.seeds)
    nees = np.array([r["nees"] for r in rows])
    ratio = np.array([r["err"] / r["drift"] for r in rows])
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], 2 * len(rows))
    print(f"\n{len(rows)} seeds, budget {a.budget}: NEES sum {nees.sum():.1f} (mean {nees.mean():.2f}, 2 if consistent), "
          f"chi-square({2 * len(rows)}) bounds [{lo:.1f}, {hi:.1f}]")
    print(f"error at the end of the coast: median {np.median([r['err'] for r in rows]):.2f} m; free-inertial drift "
          f"median {np.median([r['drift'] for r in rows]):.1f} m")
    q = np.percentile(ratio, [50, 90, 100])
    print(f"ratio error / free drift: median {q[0]:.3f}, 90 % {q[1]:.3f}, max {q[2]:.3f}; "
          f"{int(np.sum(ratio > RATIO_BOUND))} of {len(rows)} above {RATIO_BOUND}")
    print(f"wall time {wall:.1f} s per seed")


if __name__ == "__main__":
    main()
