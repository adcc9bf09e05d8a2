"""Speed of the strapdown mechanization on seed-male's IMU data (100 Hz, tactical grade).

    .venv/bin/python benchmarks/strapdown.py [--segment-minutes 10] [--repeat 3]

Prints the real-time factor (flown seconds per CPU second of the process, one thread) of

* one whole-route call (``vertical="external"``, as the inertial stage runs it; and
  ``"free"``), recording every epoch, by windows (the default for long records) and, as
  the reference, interval by interval (``method="loop"``: the implementation before the
  windows, bit for bit), with the largest difference between the two;
* the filter's pattern: 0.5 s segments (50 intervals) chained with
  :func:`oins.fusion.strapdown.segment_carry` (``vertical="free"``), over the first
  ``--segment-minutes`` of the route (interval by interval: at 50 intervals numpy's
  per-call cost exceeds the loop's).

The best of ``--repeat`` runs is kept (the machine is shared). Building the truth and the
IMU data takes about half a minute and is not timed.
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import Strapdown, segment_carry, state_from_truth  # noqa: E402
from oins.scenarios.schema import load_scenario  # noqa: E402
from oins.scenarios.trajectory import generate  # noqa: E402
from oins.sensors import imu  # noqa: E402

SEGMENT_STEPS = 50  # 0.5 s at 100 Hz, the filter's propagation step


def _best(fn, repeat):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t0)
    return best, out


def run_segments(sd, s0, t, dth, dv, n_steps=SEGMENT_STEPS):
    """Chain ``n_steps``-interval calls over the whole record; returns the last segment."""
    carry = (None, None)
    nav = s0
    sol = None
    for i0 in range(0, len(dth), n_steps):
        i1 = min(i0 + n_steps, len(dth))
        sol = sd.run(nav, t[i0:i1 + 1], dth[i0:i1], dv[i0:i1], prev_increments=carry[0], prev_state=carry[1])
        carry = segment_carry(sol, dth[i0:i1], dv[i0:i1])
        nav = sol.state(len(sol) - 1)
    return sol


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segment-minutes", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)

    sc = load_scenario("seed-male")
    spec = sc.route.spec()
    t0 = time.perf_counter()
    fine = generate(spec, oversample=2)
    rng = np.random.default_rng(1)
    d = imu.simulate(fine, imu.draw_errors("tactical", rng), rng, oversample=2)
    print(f"seed-male: {d.t_s[-1] / 3600:.2f} h, {len(d)} IMU intervals at 100 Hz, tactical "
          f"(truth + IMU built in {time.perf_counter() - t0:.0f} s)")
    s0 = state_from_truth(fine)
    h, vu = fine.h_m[::2], fine.v_n_mps[::2, 2]
    dur = float(d.t_s[-1] - d.t_s[0])
    for vertical in ("external", "free"):
        sd = Strapdown(spec.ellipsoid, vertical)
        kw = dict(h_ext_m=h, v_u_ext_mps=vu) if vertical == "external" else {}
        cpu, sol = _best(lambda: sd.run(s0, d.t_s, d.dtheta_rad, d.dv_mps, method="windows", **kw), a.repeat)
        print(f"whole route, vertical={vertical:<8} windows  {cpu:6.2f} s CPU  {cpu / len(d) * 1e6:6.2f} us/step  "
              f"{dur / cpu:7.0f}x real time")
        if vertical == "external":
            cpu_ref, ref = _best(lambda: sd.run(s0, d.t_s, d.dtheta_rad, d.dv_mps, method="loop", **kw), 1)
            err = errors_against_truth(sol, ref, ellipsoid=spec.ellipsoid)
            print(f"whole route, vertical={vertical:<8} loop     {cpu_ref:6.2f} s CPU  "
                  f"{cpu_ref / len(d) * 1e6:6.2f} us/step  {dur / cpu_ref:7.0f}x real time  (windows {cpu_ref / cpu:.1f}x "
                  f"faster; max difference {np.max(err['horizontal_m']):.1e} m, "
                  f"{np.max(np.abs(err['v_n_mps'])):.1e} m/s)")
    k = int(round(a.segment_minutes * 60 / spec.time_step_s))
    sd = Strapdown(spec.ellipsoid, "free")
    cpu, _ = _best(lambda: run_segments(sd, s0, d.t_s[:k + 1], d.dtheta_rad[:k], d.dv_mps[:k]), a.repeat)
    calls = -(-k // SEGMENT_STEPS)
    print(f"0.5 s segments, vertical=free, {calls} calls over {a.segment_minutes:g} min: {cpu:6.2f} s CPU  "
          f"{cpu / calls * 1e6:6.0f} us/call  {k * spec.time_step_s / cpu:7.0f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
