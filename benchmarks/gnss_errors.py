"""Pseudorange error statistics per source on seed-male, against the seed's magnitudes.

Run::

    .venv/bin/python benchmarks/gnss_errors.py [--scenario seed-male] [--step 1.0] [--truth-step 0.01]

Prints, over all tracked (epoch, satellite) pairs of the nominal run: rms / 95 % / max of
each error component, the zenith and 5 deg values of the troposphere and ionosphere
before correction (seed: tropo 2 m at zenith to 25 m at 5 deg, models remove ~90 %;
iono 3 m night / 15 m day at zenith, ~25 % left after a single-frequency model), the
residual fractions after the receiver's models, satellites in view, DOP, and the SPP 95 %
errors and RAIM figures with four error budgets: the receiver's own (the datasheet
``[gnss] spp_*`` keys, what ``oins fly`` uses), one matched to the simulated errors, and
that one with every one-sigma assumption wrong by a factor of 2 either way; and the
simulation's wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from oins.fusion import scoring, spp
from oins.scenarios.schema import load_scenario
from oins.scenarios.trajectory import generate
from oins.sensors.gnss import iono, tropo
from oins.sensors.gnss.error_budget import PseudorangeErrorBudget, simulation_matched_keys
from oins.sensors.gnss.stage import rng_streams, simulate_scenario


def scaled(budget: PseudorangeErrorBudget, factor: float) -> PseudorangeErrorBudget:
    """Every one-sigma assumption of ``budget`` times ``factor`` (the common shares kept)."""
    return dataclasses.replace(budget, iono_fraction=budget.iono_fraction * factor,
                               tropo_fraction=budget.tropo_fraction * factor,
                               multipath_zenith_m=budget.multipath_zenith_m * factor,
                               multipath_low_m=budget.multipath_low_m * factor, sis_gps_m=budget.sis_gps_m * factor,
                               sis_glonass_m=budget.sis_glonass_m * factor)


def stats(x):
    x = np.asarray(x)
    return np.sqrt(np.mean(x**2)), np.percentile(np.abs(x), 95), np.abs(x).max()


def raim_monte_carlo(meas, pfa: float, every: int = 30, step_m: float = 30.0, budget=None) -> None:
    """A ``step_m`` step on each tracked satellite in turn, every ``every``-th epoch; detection by elevation."""
    prc = meas.pr_corrected_m
    bins = ((5, 10), (10, 15), (15, 30), (30, 90))
    det = {b: [0, 0, 0] for b in bins}
    for k in range(0, len(meas.t_s), every):
        cols = np.flatnonzero(meas.tracked[k])
        if len(cols) < 6:
            continue
        R = meas.covariance(k, cols, budget)
        f = spp.solve_epoch(meas.sat_pos_m[k, cols], prc[k, cols], R, meas.system[cols], None, True, pfa)
        for i in range(len(cols)):
            pr = prc[k, cols].copy()
            pr[i] += step_m
            g = spp.solve_epoch(meas.sat_pos_m[k, cols], pr, R, meas.system[cols], f.pos_m, True, pfa)
            e = math.degrees(meas.el_rad[k, cols[i]])
            b = next(b for b in bins if b[0] <= e < b[1] or (b == bins[-1] and e >= b[0]))
            det[b][0] += 1
            det[b][1] += g.fault_detected
            det[b][2] += g.fault_detected and g.excluded[:1] == [i]
    tot = np.sum([v for v in det.values()], axis=0)
    print(f"  RAIM Monte Carlo, {step_m:g} m step on each tracked satellite in turn (every {every}-th epoch):")
    for b, (n, d, c) in det.items():
        if n:
            print(f"    elevation {b[0]:2d}-{b[1]:<2d} deg: {n:5d} trials, detected {100 * d / n:6.2f} %, "
                  f"faulty one excluded {100 * c / max(d, 1):6.2f} % of detections")
    print(f"    all: {tot[0]} trials, detected {100 * tot[1] / tot[0]:.2f} %, correct exclusion {100 * tot[2] / max(tot[1], 1):.2f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="seed-male")
    ap.add_argument("--step", type=float, default=1.0, help="GNSS epoch step, s")
    ap.add_argument("--truth-step", type=float, default=0.01, help="trajectory step, s")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--raim-every", type=int, default=30, help="RAIM Monte Carlo on every n-th epoch")
    a = ap.parse_args()

    sc = load_scenario(a.scenario)
    t0 = time.perf_counter()
    truth = generate(dataclasses.replace(sc.route.spec(), time_step_s=a.truth_step))
    t1 = time.perf_counter()
    meas, track = simulate_scenario(sc, truth, rng_streams(sc.seed if a.seed is None else a.seed), epoch_step_s=a.step)
    t2 = time.perf_counter()
    cfg = sc.gnss
    tr = meas.tracked
    el = meas.el_rad[tr]
    print(f"scenario {sc.name}: {len(meas.t_s)} epochs every {a.step:g} s, {tr.sum()} pseudoranges; "
          f"truth {t1 - t0:.1f} s, receiver + SPP {t2 - t1:.1f} s wall")
    print(f"\n{'source (tracked, m)':28s} {'rms':>8s} {'95%':>8s} {'max':>8s}")
    for name in ("iono", "iono_residual", "tropo", "tropo_residual", "multipath", "code_noise", "sis"):
        r, p, m = stats(meas.errors[name][tr])
        print(f"{name:28s} {r:8.2f} {p:8.2f} {m:8.2f}")
    r, p, m = stats(meas.errors["rate_noise"][tr])
    print(f"{'rate noise (m/s)':28s} {r:8.3f} {p:8.3f} {m:8.3f}")
    tot = sum(meas.errors[k] for k in ("iono_residual", "tropo_residual", "multipath", "code_noise", "sis"))
    r, p, m = stats(tot[tr])
    print(f"{'corrected total (no clock)':28s} {r:8.2f} {p:8.2f} {m:8.2f}")

    print("\nbefore correction, vs the seed")
    lat = float(np.mean(truth.lat_rad))
    z_sea = float(tropo.zenith_delay_m(lat, 0.0))
    z_alt = float(tropo.zenith_delay_m(lat, float(np.mean(truth.h_m))))
    m5 = float(tropo.mapping(math.radians(5.0)))
    print(f"  tropo zenith: {z_sea:.2f} m at sea level, {z_alt:.2f} m at {np.mean(truth.h_m):.0f} m "
          f"(seed 2 m); at 5 deg: {z_sea * m5:.1f} m / {z_alt * m5:.1f} m (seed 25 m)")
    low = tr & (meas.el_rad < math.radians(7.0))
    if low.any():
        print(f"  tropo simulated at 5-7 deg: mean {np.mean(meas.errors['tropo'][low]):.1f} m")
    ion = iono.KlobucharIono(cfg.iono_night_zenith_m, cfg.iono_day_zenith_m)
    print(f"  iono zenith model: night {ion.zenith_delay_m(0.0):.1f} m, 14:00 local {ion.zenith_delay_m(50400.0):.1f} m "
          f"(seed 3 / 15 m); obliquity at 5 deg {float(ion.obliquity(math.radians(5.0))):.2f}")
    zm = meas.iono_corr_m[tr] / ion.obliquity(np.maximum(el, math.radians(1.0)))
    zt = meas.errors["iono"][tr] / ion.obliquity(np.maximum(el, math.radians(1.0)))
    print(f"  iono zenith-equivalent along the flight (local time {8 + 45 / 15:.0f}:00 .. 13:00): model "
          f"{zm.min():.1f} .. {zm.max():.1f} m, truth (model x (1 + residual)) {zt.min():.1f} .. {zt.max():.1f} m")
    ri = math.sqrt(np.mean(meas.errors["iono_residual"][tr] ** 2) / np.mean(meas.errors["iono"][tr] ** 2))
    rt = math.sqrt(np.mean(meas.errors["tropo_residual"][tr] ** 2) / np.mean(meas.errors["tropo"][tr] ** 2))
    print(f"  residual after the receiver's models: iono {100 * ri:.0f} % (seed ~25 %), tropo {100 * rt:.0f} % (seed ~10 %)")

    print("\nby elevation (tracked):  el bin    n   iono   tropo   mp    noise  receiver sigma_pr_m (independent part)")
    for lo, hi in ((5, 10), (10, 20), (20, 40), (40, 90)):
        b = tr & (meas.el_rad >= math.radians(lo)) & (meas.el_rad < math.radians(hi))
        if b.any():
            e = meas.errors
            print(f"{'':24s}{lo:3d}-{hi:<3d} {b.sum():6d} {np.sqrt(np.mean(e['iono'][b]**2)):6.1f} "
                  f"{np.sqrt(np.mean(e['tropo'][b]**2)):6.1f} {np.sqrt(np.mean(e['multipath'][b]**2)):6.2f} "
                  f"{np.sqrt(np.mean(e['code_noise'][b]**2)):6.2f} {np.mean(meas.sigma_pr_m[b]):6.2f}")

    gps, glo = meas.count_tracked("GPS"), meas.count_tracked("GLONASS")
    err = scoring.enu_errors(track.pos_m, meas.rx_pos_m, truth.ellipsoid)
    ok = track.valid
    print(f"\nsatellites tracked: GPS mean {gps.mean():.1f} (min {gps.min()}, max {gps.max()}), "
          f"GLONASS mean {glo.mean():.1f} (min {glo.min()}, max {glo.max()})")
    print(f"PDOP mean {np.nanmean(track.pdop):.2f}, HDOP {np.nanmean(track.hdop):.2f}, VDOP {np.nanmean(track.vdop):.2f}")
    matched = PseudorangeErrorBudget.from_config(cfg.model_copy(update=simulation_matched_keys(cfg)))
    budgets = {"receiver's own (datasheet spp_* keys)": None, "matched to the simulation": matched,
               "matched x 2": scaled(matched, 2.0), "matched x 0.5": scaled(matched, 0.5)}
    for label, budget in budgets.items():
        tk = track if budget is None else spp.spp_track(meas, cfg.raim_pfa, cfg.raim, truth.ellipsoid, budget)
        err = scoring.enu_errors(tk.pos_m, meas.rx_pos_m, truth.ellipsoid)
        ok = tk.valid
        dof = tk.n_used[ok] - 5.0
        print(f"\nSPP + RAIM weighted with the {label} error budget:")
        print(f"  SPP 95 %: horizontal {np.percentile(np.hypot(err[ok, 0], err[ok, 1]), 95):.2f} m (SPS <= 9), "
              f"vertical {np.percentile(np.abs(err[ok, 2]), 95):.2f} m (SPS <= 15); "
              f"mean T / dof {np.mean(tk.test_statistic[ok] / dof):.2f} (1 when the budget is right)")
        print(f"  RAIM (pfa {cfg.raim_pfa:g}): alarms on nominal epochs {tk.fault_detected.sum()} / {ok.sum()}")
        raim_monte_carlo(meas, cfg.raim_pfa, every=a.raim_every, budget=budget)
    print(f"receiver clock: bias {meas.clock_bias_m[0]:.1f} -> {meas.clock_bias_m[-1]:.1f} m, "
          f"drift {meas.clock_drift_mps[0]:.2f} -> {meas.clock_drift_mps[-1]:.2f} m/s ({cfg.oscillator})")


if __name__ == "__main__":
    main()
