"""Free-inertial benchmark on seed-male: 30-min errors per IMU grade beside the seed's figures,
and the speed of strapdown + covariance propagation as a real-time factor.

Run: ``.venv/bin/python benchmarks/free_inertial.py`` (about a minute on 2 cores).

Each grade is flown twice over the first 30 min: with its constant errors at +1 sigma on
every axis (bias, scale factor, misalignment; no noise: a deterministic unit case) and with
one seeded random draw of all its errors (noise and Gauss-Markov included, seed 1). The
vertical channel is the seed's two-channel mode (height and vertical speed from outside).
The seed (figures 22-26, table 2) reports 237 m and 845 m position errors and 0.47 and
1.03 m/s velocity errors after 30 min, without stating its IMU grade; its figure and table
swap latitude and longitude, so the figures are compared as (smaller, larger) pairs.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from oins.fusion import error_model as em
from oins.fusion.propagation import propagate_covariance
from oins.fusion.scoring import errors_against_truth
from oins.fusion.strapdown import Strapdown, state_from_truth
from oins.scenarios.inertial import initial_covariance
from oins.scenarios.schema import load_scenario
from oins.scenarios.trajectory import generate
from oins.sensors import imu

SEED_POSITION_M = (237.0, 845.0)
SEED_VELOCITY_MPS = (0.47, 1.03)
ARCMIN = math.pi / (180 * 60)


def _attitude_errors(sol, fine, k):
    r, p, y = sol.euler()
    rt, pt, yt = fine.roll_rad[2 * k], fine.pitch_rad[2 * k], fine.heading_rad[2 * k]
    dy = (y[-1] - yt + math.pi) % (2 * math.pi) - math.pi
    return (r[-1] - rt) / ARCMIN, (p[-1] - pt) / ARCMIN, dy / ARCMIN


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="free-inertial span for the error table")
    ap.add_argument("--cov-step", type=float, default=1.0, help="covariance propagation step, s")
    args = ap.parse_args(argv)

    sc = load_scenario("seed-male")
    spec = sc.route.spec()
    t0 = time.perf_counter()
    fine = generate(spec, oversample=2)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    ideal = imu.simulate(fine, oversample=2)
    t_imu = time.perf_counter() - t0
    h, vu = fine.h_m[::2], fine.v_n_mps[::2, 2]
    sd = Strapdown(spec.ellipsoid, "external")
    s0 = state_from_truth(fine)
    k = int(round(args.minutes * 60 / spec.time_step_s))
    print(f"seed-male: {fine.t_s[-1] / 3600:.2f} h route, truth (x2 oversampled) {t_gen:.1f} s, ideal IMU {t_imu:.2f} s")
    print(f"\nFree-inertial errors after {args.minutes:.0f} min (vertical channel external, 100 Hz IMU)")
    print(f"{'grade':<11}{'case':<10}{'lat m':>10}{'lon m':>10}{'V_N m/s':>10}{'V_E m/s':>10}"
          f"{'roll am':>9}{'pitch am':>9}{'head am':>9}{'1-sig N m':>11}{'1-sig E m':>11}  (am = arcmin)")
    print(f"{'seed':<11}{'fig 22-26':<10}{'237 / 845 (swapped)':>20}{'0.47 / 1.03':>20}")
    dts = np.diff(ideal.t_s[: k + 1])
    rows = {}
    for grade in ("ideal", "navigation", "tactical", "mems"):
        g = imu.GRADES[grade]
        cases = [("+1 sigma", imu.draw_errors(grade, None).with_(
                    gyro_arw_rad_sqrts=np.zeros(3), gyro_gm_sigma_radps=np.zeros(3),
                    accel_vrw_mps_sqrts=np.zeros(3), accel_gm_sigma_mps2=np.zeros(3)), None)]
        if grade != "ideal":
            rng = np.random.default_rng(1)
            cases.append(("draw s=1", imu.draw_errors(grade, rng), rng))
        for label, errs, rng in cases:
            d = imu.apply_errors(ideal.t_s[: k + 1], ideal.dtheta_rad[:k], ideal.dv_mps[:k], errs, rng)
            every = int(round(args.cov_step / dts[0]))
            sol_full = sd.run(s0, d.t_s, d.dtheta_rad, d.dv_mps, h[: k + 1], vu[: k + 1], record_every=every)
            sol = type(sol_full)(*(getattr(sol_full, f)[[0, -1]] for f in
                                   ("t_s", "lat_rad", "lon_rad", "h_m", "v_n_mps", "q_nb_wxyz")))
            err = errors_against_truth(sol, fine, stride=2 * k)
            r, p, y = _attitude_errors(sol, fine, k)
            P0 = initial_covariance(errs, g, np.zeros(3))
            _, sig, _ = propagate_covariance(sol_full, d, P0, em.noise_psd(errs), spec.ellipsoid, "external", every)
            n, e = err["north_m"][-1], err["east_m"][-1]
            vn, ve = err["v_n_mps"][-1, 1], err["v_n_mps"][-1, 0]
            rows[(grade, label)] = (n, e, vn, ve)
            print(f"{grade:<11}{label:<10}{n:>10.1f}{e:>10.1f}{vn:>10.3f}{ve:>10.3f}{r:>9.2f}{p:>9.2f}{y:>9.2f}"
                  f"{sig[-1, em.IN]:>11.1f}{sig[-1, em.IE]:>11.1f}")

    # which grade is closest to the seed (log-distance of the sorted magnitudes)
    def distance(v):
        pos = sorted([abs(v[0]), abs(v[1])])
        vel = sorted([abs(v[2]), abs(v[3])])
        ref = list(SEED_POSITION_M) + list(SEED_VELOCITY_MPS)
        got = pos + vel
        return float(np.sqrt(np.mean([math.log(max(a, 1e-9) / b) ** 2 for a, b in zip(got, ref)])))

    scored = sorted(((distance(v), key) for key, v in rows.items() if key[0] != "ideal"))
    print("\nCloseness to the seed's 30-min magnitudes (rms of log ratios, 0 = identical):")
    for dist, (grade, label) in scored:
        print(f"  {grade:<11}{label:<10}{dist:6.2f}  (x{math.exp(dist):.1f})")
    best = scored[0][1][0]
    print(f"=> the '{best}' grade reproduces the seed's magnitudes")

    # speed: strapdown over the whole route + covariance propagation at its own rate
    errs = imu.draw_errors("tactical", np.random.default_rng(1))
    d = imu.apply_errors(ideal.t_s, ideal.dtheta_rad, ideal.dv_mps, errs, np.random.default_rng(2))
    every = int(round(args.cov_step / spec.time_step_s))
    t0 = time.perf_counter()
    sol = sd.run(s0, d.t_s, d.dtheta_rad, d.dv_mps, h, vu, record_every=every)
    t_sd = time.perf_counter() - t0
    t0 = time.perf_counter()
    P0 = initial_covariance(errs, imu.GRADES["tactical"], np.zeros(3))
    _, sig, _ = propagate_covariance(sol, d, P0, em.noise_psd(errs), spec.ellipsoid, "external", every,
                                     gyro_bias_tau_s=errs.gyro_gm_tau_s, accel_bias_tau_s=errs.accel_gm_tau_s)
    t_cov = time.perf_counter() - t0
    dur = float(d.t_s[-1] - d.t_s[0])
    print(f"\nSpeed on the whole route ({dur:.0f} s, {len(d)} IMU steps at 100 Hz, covariance every {args.cov_step:g} s):")
    print(f"  strapdown            {t_sd:6.2f} s  ({t_sd / len(d) * 1e6:.2f} us/step, {dur / t_sd:7.0f}x real time)")
    print(f"  covariance (21x21)   {t_cov:6.2f} s  ({t_cov / len(sig) * 1e6:.0f} us/step)")
    print(f"  strapdown + cov      {t_sd + t_cov:6.2f} s  => {dur / (t_sd + t_cov):7.0f}x real time (target >= 500x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
