"""Mapping accuracy: the filter's reference points (landmarks) against the mesh truth, per seed.

Usage::

    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/mapping.py                  # demo, rendered, seeds 0-2, 120 s
    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/mapping.py --exact --duration 150 --seeds 0-4
    PYOPENGL_PLATFORM=osmesa .venv/bin/python benchmarks/mapping.py --scenario seed-male --duration 600
    .venv/bin/python benchmarks/mapping.py --from-runs RUN [RUN ...]   # the figures of finished runs or replays

Prints, per seed, the landmarks scored, their horizontal and vertical error 95 % (m), the mean
NEES over the landmarks at their drop (3 dof, with the chi-square 95 % bounds of a mean over
that many landmarks counted as ``N / tau``: they share the INS error, ``tau`` is the
integrated autocorrelation time of their NEES sequence; ``metrics.mapping.nees``) and the
joint NEES of the landmarks in use at the end (their joint covariance: a proper chi2(3 k)),
then the same figures against the truth of the landmark's first frame alone (``birth``: that
frame's detection noise included; NaN in the exact mode, whose truth is the map node) and for
the landmarks as the filter recorded them, before their refinement with the final camera
calibration (``[filter] refine_landmarks``; NaN when no landmark was refined: ``--exact``
turns the calibration states off unless ``--set filter.camera_calibration=true``).
``--from-runs``: the same line for each finished run or replay folder (its ``metrics.json``),
e.g. the whole seed route flown once and replayed with other filter settings
(``oins replay RUN --set filter.pixel_sigma_px=0.7``).
``--exact`` replaces rendering and tracking by exact projections of map points with 0.5 px of
noise (``[filter] camera_measurements = "exact"``, map error 0, ``map_sigma_m`` 0.01 and no map-error
state (``map_bias_sigma_m`` 0): the points
are the map's nodes, the landmark's start models the map's departure from its tangent plane).
The issue's target (horizontal 95 % <= 5 m, NEES inside its bounds) is for nominal seed-male.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def _seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="demo")
    p.add_argument("--seeds", default="0-2")
    p.add_argument("--duration", type=float, default=120.0)
    p.add_argument("--exact", action="store_true", help="exact pixels of map points (no rendering)")
    p.add_argument("--set", action="append", default=[], help="scenario override (repeatable)")
    p.add_argument("--from-runs", nargs="+", metavar="RUN", help="print the figures of these finished run folders")
    a = p.parse_args()
    if a.from_runs:
        _from_runs(a.from_runs)
        return

    from oins.scenarios.runner import STAGES, RunContext, fly
    from oins.scenarios.schema import load_scenario

    def fly_exact(sc, out, seed, duration_s):
        # no rendering: the stages but render, vision (which would render every frame) and the radar altimeter
        out.mkdir(parents=True)
        ctx = RunContext(scenario=sc, seed=seed, out_dir=out, duration_s=duration_s)
        for name, stage in STAGES:
            if name not in ("render", "vision", "radar_altimeter"):
                stage(ctx)
        return ctx.metrics

    over = ["camera.preview_frames=0"]
    if a.exact:
        over += ['filter.camera_measurements="exact"', "filter.exact_pixel_noise_px=0.5", "filter.pixel_sigma_px=0.5",
                 "filter.map_sigma_m=0.01", "filter.map_bias_sigma_m=0.0", "height_map.error_sigma_m=0.0", "filter.camera_calibration=false",
                 "filter.radar_altimeter=false"]
    over += list(a.set)  # last: the user's --set wins over the mode's settings
    sc = load_scenario(a.scenario, overrides=over)
    _header(f"{a.scenario}, {a.duration:g} s, {'exact pixels' if a.exact else 'rendered frames, Harris tracks'}")
    flown = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in _seeds(a.seeds):
            t0 = time.perf_counter()
            out = Path(tmp) / f"s{seed}"
            m = (fly_exact(sc, out, seed, a.duration) if a.exact
                 else fly(sc, out, seed=seed, duration_s=a.duration, report=False))
            _row(str(seed), m, time.perf_counter() - t0)
            flown.append(m)
    _pooled(flown)


def _row(label: str, m: dict, wall_s: float) -> None:
    nan = float("nan")
    mp = m.get("mapping", {})
    n = mp.get("nees", {})
    j = mp.get("nees_final_joint", {})
    b = n.get("bounds_95_effective", [nan] * 2)
    jb = j.get("bounds_95", [nan] * 2)
    h = m.get("filter", {}).get("horizontal_error_m", {}).get("p95", nan)
    print(f"{label:>12} {mp.get('scored', 0):>9} {mp.get('horizontal_error_95_m', nan):>7.2f} "
          f"{mp.get('vertical_error_95_m', nan):>7.2f} {mp.get('horizontal_error_median_m', nan):>7.2f} "
          f"{n.get('mean', nan):>6.2f} {b[0]:>6.2f}-{b[1]:<6.2f} {j.get('value', nan):>10.1f} "
          f"{j.get('dof', 0):>4} {jb[0]:>6.1f}-{jb[1]:<6.1f} {h:>12.2f} {wall_s:>7.0f}"
          + "".join(f"  | {r.get('horizontal_error_95_m', nan):>6.2f} {r.get('vertical_error_95_m', nan):>6.2f} "
                    f"{r.get('nees', {}).get('mean', nan):>5.2f}"
                    for r in (mp.get("birth_frame_truth", {}), mp.get("as_recorded", {}))), flush=True)


def _header(title: str) -> None:
    print(title)
    print(f"{'seed / run':>12} {'landmarks':>9} {'h95 m':>7} {'v95 m':>7} {'h50 m':>7} {'NEES':>6} {'bounds 95 %':>13} "
          f"{'joint end':>10} {'dof':>4} {'bounds 95 %':>13} {'filter h95 m':>12} {'wall s':>7}  "
          f"| birth: {'h95 m':>6} {'v95 m':>6} {'NEES':>5}  | as recorded: {'h95 m':>6} {'v95 m':>6} {'NEES':>5}")


def _refuse(message: str) -> None:
    import sys

    print(f"benchmarks/mapping.py: {message}", file=sys.stderr)
    sys.exit(2)


def _from_runs(dirs) -> None:
    import json

    runs = []
    for d in dirs:  # every folder read and checked before a line is printed
        path = Path(d) / "metrics.json"
        if not path.is_file():
            _refuse(f"{path}: no metrics.json (not a finished run or replay folder)")
        try:
            m = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            _refuse(f"{path}: not readable JSON ({e})")
        if not isinstance(m, dict) or not isinstance(m.get("mapping"), dict):
            _refuse(f"{path}: no 'mapping' object (a run without camera rows has no landmarks)")
        runs.append((Path(d).name, m))
    _header("finished runs (metrics.json)")
    for name, m in runs:
        _row(name, m, float(m.get("timing", {}).get("wall_s", float("nan"))))
    _pooled([m for _, m in runs])


def _pooled(ms: list[dict], h95_target_m: float = 5.0) -> None:
    """The runs together: how many meet the horizontal 95 % target and have their landmark NEES
    inside its bounds, and the NEES pooled over the runs (each run's mean weighted by its effective
    landmark count N_i, bounds chi2(3 sum N_i) / sum N_i: a test over seeds, not of one draw)."""
    import math

    from scipy.stats import chi2

    if len(ms) < 2:
        return
    nan = float("nan")
    rows = [(m["mapping"].get("horizontal_error_95_m", nan), m["mapping"].get("nees", {})) for m in ms]
    h_ok = sum(h <= h95_target_m for h, _ in rows)
    inside = below = 0
    total_n = total_w = 0.0
    for _, n in rows:
        lo, hi = n.get("bounds_95_effective", [nan, nan])
        mean, n_eff = n.get("mean", nan), n.get("effective_samples", nan)
        inside += lo <= mean <= hi
        below += mean < lo
        if math.isfinite(n_eff) and math.isfinite(mean):
            total_n += n_eff
            total_w += n_eff * mean
    pooled = total_w / total_n if total_n > 0 else nan
    lo, hi = ((chi2.ppf(0.025, 3 * total_n) / total_n, chi2.ppf(0.975, 3 * total_n) / total_n)
              if total_n > 0 else (nan, nan))
    print(f"{len(ms)} runs: horizontal 95 % <= {h95_target_m:g} m in {h_ok} of {len(ms)}; landmark NEES inside its "
          f"bounds in {inside} of {len(ms)} ({below} below, underconfident); pooled NEES {pooled:.2f} over "
          f"{total_n:.0f} effective landmarks, bounds 95 % {lo:.2f}-{hi:.2f}")


if __name__ == "__main__":
    main()
