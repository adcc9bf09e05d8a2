"""Integrity monitor figures over seeds: detection delay, false alarms, horizontal error, wave ramp
estimate, protection-level bounding.

Run::

    .venv/bin/python benchmarks/integrity.py --scenario seed-male-spoofed --seeds 1-5 [--camera off]
    .venv/bin/python benchmarks/integrity.py --scenario demo --faults spoofed --seeds 1-10
    .venv/bin/python benchmarks/integrity.py --from-campaigns mc/seed-male-wave   # `oins campaign` folders

``--scenario`` is a built-in name or a TOML file; ``--faults spoofed|wave|none`` replaces its
faults by demo-length equivalents of the seed-male ones (:data:`DEMO_FAULTS`: spoofing 1 m/s
from 150 s; a 0.05 m/s ramp on GPS 20 from 100 s to 250 s). ``--camera off`` (the default)
removes the camera and the vision front end (the runs this machine affords: a 40-min run is
about a minute); ``on`` flies the rendered camera (slow). The stages run in-process
(truth, baro, inertial, gnss, radar altimeter, filter), the truth shared by the seeds.

Prints per seed: detection delay of each injected fault, false alarms, exclusions, maximum
horizontal error (whole run, and after the first fault), the wave states' rate estimate minus
the true rate in its sigmas, the share of epochs whose horizontal / vertical error exceeds
the HPL / VPL; then their statistics over the seeds and the wall time per seed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from oins.scenarios.runner import STAGES, RunContext
from oins.scenarios.schema import load_scenario

#: Demo-route equivalents of the seed-male-spoofed / seed-male-wave faults (GPS 20 is tracked at
#: 45-58 deg over 80-290 s of the demo).
DEMO_FAULTS = {
    "spoofed": [{"kind": "gnss_spoofing", "start_s": 150.0, "offset0_enu_m": [0.0, 0.0, 0.0],
                 "offset_rate_enu_mps": [0.6, 0.8, 0.0]}],
    "wave": [{"kind": "gnss_wave", "system": "GPS", "prn": 20, "start_s": 100.0, "end_s": 250.0, "c1_mps": 0.05}],
    "none": [],
}
PIPE = ("baro", "inertial", "gnss", "radar_altimeter", "filter")


def seeds_arg(text: str) -> list[int]:
    """``"1-5"`` or ``"7,1,2"`` -> list of seeds."""
    if "-" in text:
        a, b = (int(x) for x in text.split("-"))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",")]


def scenario_for(name: str, faults: str | None = None, camera: bool = False):
    """The scenario ``name`` with ``faults`` (a key of :data:`DEMO_FAULTS`) and without the camera
    (unless ``camera``)."""
    from oins.scenarios.schema import parse_scenario

    sc = load_scenario(name)
    if faults is not None:
        data = sc.model_dump(mode="json", exclude_none=True)
        data["faults"] = DEMO_FAULTS[faults]
        sc = parse_scenario(data, f"{name} + {faults}")
    if not camera:
        sc = sc.model_copy(update={"camera": None, "vision": None})
    return sc


def fly_seed(sc, seed: int, out: Path, duration_s=None, base=None):
    """Run the pipeline of ``sc`` for ``seed`` in-process; returns the context."""
    ctx = RunContext(scenario=sc, seed=seed, out_dir=out, duration_s=duration_s,
                     truth=None if base is None else base.truth)
    if base is None:
        dict(STAGES)["truth"](ctx)
    else:
        ctx.products["truth_fine"] = base.products["truth_fine"]
    for name, stage in STAGES:
        if name in PIPE or (name == "render" and sc.camera is not None):
            stage(ctx)
    return ctx


def figures(ctx) -> dict:
    """Per-seed figures from the run's metrics and filter result (scoring side)."""
    from oins.fusion.scoring import errors_against_truth

    res = ctx.products["filter"]
    stride = int(round((res.solution.t_s[1] - res.solution.t_s[0]) / (ctx.truth.t_s[1] - ctx.truth.t_s[0])))
    err = errors_against_truth(res.solution, ctx.truth, stride=stride)
    return figures_from(ctx.metrics, res.solution.t_s, err["horizontal_m"])


def figures_from(metrics: dict, t, h, nav=None) -> dict:
    """Per-seed figures from a run's ``metrics`` and its horizontal error ``h`` (m) at times ``t``
    (s); with ``nav`` (the columns of ``nav.csv``), the largest normalized error inside each
    vision fade."""
    m = metrics["integrity"]
    t, h = np.asarray(t, float), np.asarray(h, float)
    starts = [d["start_s"] for d in m["detections"]]
    after = t >= min(starts) if starts else np.zeros(len(t), bool)
    waves = [w["rate_error_sigmas"] for w in m.get("wave_estimates", [])]
    nominal = {}
    if nav is not None:  # the epochs before the first injected fault: a nominal flight
        pre = ~after if starts else np.ones(len(t), bool)
        v = np.abs(nav["err_u_m"][pre])
        nominal = {"epochs": int(pre.sum()), "hpl_exceeded": int(np.sum(h[pre] > nav["hpl_m"][pre])),
                   "vpl_exceeded": int(np.sum(v > nav["vpl_m"][pre]))}
    fades = metrics.get("filter", {}).get("camera", {}).get("fades", {})
    fade_rows = []
    for iv in fades.get("intervals", []):
        row = dict(iv)
        if nav is not None:
            t1 = iv["t_end_s"] if iv["t_end_s"] is not None else t[-1]
            sel = (t >= iv["t_start_s"]) & (t <= t1)
            z = np.abs(np.stack([nav[f"err_{a}_m"][sel] / nav[f"sigma_{a}_m"][sel] for a in "enu"]))
            row["max_sigmas"] = float(z.max()) if z.size else float("nan")
            row["outside_3sigma"] = float(np.mean(z > 3.0)) if z.size else float("nan")
        fade_rows.append(row)
    return {"delays": m["detection_delay_s"], "false_alarms": m["false_alarms"], "exclusions": m["exclusions"],
            "max_h": float(np.max(h)), "max_h_after": float(np.max(h[after])) if after.any() else float("nan"),
            "wave_sigmas": waves, "removed": [w["states_removed_s"] for w in m.get("wave_estimates", [])],
            "hpl_exc": m["protection"]["hpl_exceeded_share"], "vpl_exc": m["protection"]["vpl_exceeded_share"],
            "hpl_med": m["protection"]["hpl_median_m"], "events": m["events"],
            "fa_events": m["false_alarm_events"], "fades": fade_rows, "nominal": nominal}


def from_campaigns(folders: list[str]) -> list[tuple[int, dict]]:
    """(seed, figures) of every finished run of ``oins campaign`` folders (``runs/seed_NNNN``)."""
    import json

    from oins import io

    out = []
    for folder in folders:
        for mfile in sorted(Path(folder).glob("runs/seed_*/metrics.json")):
            cols, data = io.read_table(mfile.parent / "nav")
            nav = {c: data[:, j] for j, c in enumerate(cols)}
            h = np.hypot(nav["err_e_m"], nav["err_n_m"])
            out.append((int(mfile.parent.name.split("_")[1]),
                        figures_from(json.loads(mfile.read_text()), nav["t_s"], h, nav)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="seed-male-spoofed")
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("1-5"))
    ap.add_argument("--duration", type=float, default=None, help="run length, s (default: the scenario's)")
    ap.add_argument("--faults", choices=sorted(DEMO_FAULTS), default=None,
                    help="replace the scenario's faults by a demo-length equivalent")
    ap.add_argument("--camera", choices=("on", "off"), default="off")
    ap.add_argument("--from-campaigns", nargs="+", metavar="DIR",
                    help="only summarize the finished runs of `oins campaign` folders (camera on or off as flown)")
    a = ap.parse_args()
    rows = []
    wall = None
    if a.from_campaigns:
        name, cam = " + ".join(a.from_campaigns), "as flown"
        for seed, f in from_campaigns(a.from_campaigns):
            print_seed(seed, f)
            rows.append(f)
    else:
        sc = scenario_for(a.scenario, a.faults, a.camera == "on")
        name, cam = sc.name, a.camera
        with tempfile.TemporaryDirectory() as tmp:
            base = None
            t0 = time.perf_counter()
            for seed in a.seeds:
                out = Path(tmp) / f"s{seed}"
                out.mkdir()
                ctx = fly_seed(sc, seed, out, a.duration, base)
                base = base or ctx
                f = figures(ctx)
                print_seed(seed, f)
                rows.append(f)
            wall = (time.perf_counter() - t0) / len(a.seeds)
    if not rows:
        raise SystemExit("no finished runs")
    delays = np.array([x for r in rows for x in r["delays"] if x is not None], float)
    missed = sum(x is None for r in rows for x in r["delays"])
    fa = np.array([r["false_alarms"] for r in rows])
    mh = np.array([r["max_h"] for r in rows])
    mha = np.array([r["max_h_after"] for r in rows])
    ws = np.array([x for r in rows for x in r["wave_sigmas"] if x is not None], float)
    he = np.array([r["hpl_exc"] for r in rows])
    ve = np.array([r["vpl_exc"] for r in rows])
    print(f"\n{len(rows)} seeds of {name} (camera {cam}, faults {a.faults or 'the scenario'}):")
    if len(delays) or missed:
        print(f"  detection delay: {len(delays)} detected, {missed} missed; mean {np.mean(delays) if len(delays) else np.nan:.1f} s, "
              f"max {np.max(delays) if len(delays) else np.nan:.1f} s")
    print(f"  false alarms: total {fa.sum()} over {len(rows)} runs (per run max {fa.max()})")
    print(f"  max horizontal error: median {np.median(mh):.1f} m, max {mh.max():.1f} m; after the fault start: "
          f"median {np.nanmedian(mha) if np.isfinite(mha).any() else np.nan:.1f} m, max {np.nanmax(mha) if np.isfinite(mha).any() else np.nan:.1f} m")
    if len(ws):
        print(f"  wave rate estimate minus truth: {np.round(ws, 2).tolist()} sigma; |.| <= 3 in {int(np.sum(np.abs(ws) <= 3))} of {len(ws)}")
    print(f"  HPL exceeded: mean {100 * he.mean():.3f} %, max {100 * he.max():.3f} %; VPL exceeded: mean {100 * ve.mean():.3f} %, "
          f"max {100 * ve.max():.3f} %")
    nom = [r["nominal"] for r in rows if r["nominal"]]
    if nom:
        ne = sum(x["epochs"] for x in nom)
        print(f"  nominal epochs (before the first fault, {len(nom)} runs): {ne}; outside the HPL "
              f"{sum(x['hpl_exceeded'] for x in nom)}, outside the VPL {sum(x['vpl_exceeded'] for x in nom)}")
    fades = [fd for r in rows for fd in r["fades"]]
    if fades or a.from_campaigns:
        resumed = sum(fd["t_end_s"] is not None for fd in fades)
        worst = [fd["max_sigmas"] for fd in fades if "max_sigmas" in fd]
        print(f"  vision fades: {len(fades)} in {sum(bool(r['fades']) for r in rows)} of {len(rows)} runs, "
              f"{resumed} ended by recovered tracks; largest |error| / sigma (E, N, U) inside a fade "
              f"{max(worst) if worst else float('nan'):.2f}, share outside 3 sigma "
              f"{max((fd['outside_3sigma'] for fd in fades if 'outside_3sigma' in fd), default=float('nan')):.4f}")
    if wall is not None:
        print(f"  wall time {wall:.1f} s per seed")


def print_seed(seed: int, f: dict) -> None:
    d = ", ".join("missed" if x is None else f"{x:.0f} s" for x in f["delays"]) or "-"
    w = ", ".join("-" if x is None else f"{x:+.2f}" for x in f["wave_sigmas"]) or "-"
    fd = "; ".join(f"{x['t_start_s']:.0f}-{x['t_end_s'] if x['t_end_s'] is None else round(x['t_end_s'])} s, "
                   f"min {x['min_tracks']} tracks" + (f", max {x['max_sigmas']:.2f} sigma" if "max_sigmas" in x else "")
                   for x in f["fades"]) or "-"
    print(f"seed {seed:4d}: delay {d}; false alarms {f['false_alarms']} {[(e['t_s'], e['event'], e['satellite']) for e in f['fa_events']][:4]}; "
          f"exclusions {f['exclusions']['count']} ({', '.join(f'{k} {v:.0f} s' for k, v in f['exclusions']['excluded_s'].items()) or '-'}); "
          f"max horizontal error {f['max_h']:.1f} m (after the fault start {f['max_h_after']:.1f} m); "
          f"wave rate error {w} sigma, states removed at {f['removed']}; "
          f"HPL / VPL exceeded {100 * f['hpl_exc']:.3f} / {100 * f['vpl_exc']:.3f} % (median HPL {f['hpl_med']:.1f} m); "
          f"vision fades {fd}", flush=True)


if __name__ == "__main__":
    main()
