"""Command-line layer of the sub-commands that read or multiply runs: ``oins report``,
``oins export``, ``oins campaign``, ``oins replay``, ``oins regress``.

Part of the CLI (like :mod:`oins.cli`): it parses options, calls the library
(:mod:`oins.scenarios`) and prints the results for the user; the library itself logs and
never prints. Registered into :mod:`oins.cli` through its ``EXTRA_COMMANDS``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from oins.cliargs import add_set_option, number, positive_float

log = logging.getLogger(__name__)
_pos_int = number(int, 1)


def _seed_list(text: str) -> list[int]:
    """``"0,3,5-9"`` -> [0, 3, 5, 6, 7, 8, 9]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            part = part.strip()
            if not part:
                continue
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds like 0,3,5-9, got {text!r}") from None
    if not out or min(out) < 0 or len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"expected distinct non-negative seeds, got {text!r}")
    return out


def _add_parser(sub, name: str, help: str, description: str, epilog: str, func):
    """A sub-command with its description, examples (kept as written) and handler."""
    s = sub.add_parser(name, help=help, description=description, epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.set_defaults(func=func)
    return s


def _finished_run(path: Path) -> Path:
    from oins.errors import InputError

    if not (path / "metrics.json").is_file():
        raise InputError(f"{path}: not a finished run folder (no metrics.json)")
    return path


# --- oins report ---------------------------------------------------------------------------

def _cmd_report(args) -> int:
    from oins.scenarios.report import write_report

    run = _finished_run(args.run_dir)
    out = write_report(run, args.out)
    print(f"wrote {out}")
    return 0


def register_report(sub) -> None:
    s = _add_parser(
        sub, "report", help="write report.html of a finished run", func=_cmd_report,
        description="Build the self-contained report page (plots inline, readable offline) of a finished run "
                    "folder from its files: errors with +-3 sigma, track over the terrain with outages and "
                    "integrity events, satellites and C/N0, tracks per frame, preview frames with tracks, "
                    "metrics. `oins fly` writes it at the end of every run.",
        epilog="example:\n  oins report out/demo\nwrites: RUN_DIR/report.html (or --out)")
    s.add_argument("run_dir", type=Path, help="run folder (holds metrics.json)")
    s.add_argument("--out", type=Path, default=None, help="output HTML (default RUN_DIR/report.html)")


# --- oins export ---------------------------------------------------------------------------

def _cmd_export(args) -> int:
    from oins import io
    from oins.errors import InputError

    run = args.run_dir
    if not run.is_dir():
        raise InputError(f"{run}: no such run folder")
    tables = sorted(run.glob("*.parquet"))
    if not tables:
        raise InputError(f"{run}: no Parquet log tables to export")
    out = args.out or run
    for p in tables:
        dst = io.export_csv(p, out / (p.stem + ".csv"))
        print(f"wrote {dst}")
    return 0


def register_export(sub) -> None:
    s = _add_parser(
        sub, "export", help="write a run's Parquet logs as CSV", func=_cmd_export,
        description="Write every Parquet log table of a run folder (imu, gnss, baro, radalt, features) as CSV "
                    "with a header row; the values read back bit for bit (shortest round-trip decimals).",
        epilog="example:\n  oins export out/demo --csv --out out/demo-csv\n"
               "writes: one CSV per Parquet log (imu.csv, gnss.csv, baro.csv, radalt.csv, features.csv) into --out "
               "(default the run folder)")
    s.add_argument("run_dir", type=Path, help="run folder")
    s.add_argument("--csv", action="store_true", required=True, help="export as CSV (the only format)")
    s.add_argument("--out", type=Path, default=None, help="output folder (default: the run folder)")


# --- oins campaign -------------------------------------------------------------------------

def _cmd_campaign(args) -> int:
    from oins.cliargs import tqdm_progress
    from oins.render.cache import resolve_cache_dir
    from oins.scenarios.campaign import run_campaign
    from oins.scenarios.runfiles import format_figure
    from oins.scenarios.schema import load_scenario

    from oins.errors import ValidationError

    if args.runs is None and args.seeds is None:
        raise ValidationError("--runs", "--runs N or --seeds LIST")
    sc = load_scenario(args.scenario, args.set)
    seeds = args.seeds if args.seeds is not None else list(range(args.runs))
    if args.seeds is not None and args.runs is not None and args.runs != len(seeds):
        raise ValidationError("--runs", f"the number of --seeds ({len(seeds)})", args.runs)
    bar = tqdm_progress(f"campaign {sc.name}")

    def progress(done, total):
        bar(done / total)

    summary = run_campaign(sc, args.out, seeds, executor=args.executor, scheduler=args.scheduler,
                           workers=args.workers, duration_s=args.duration, progress=progress, overrides=args.set,
                           frame_cache=resolve_cache_dir(args.frame_cache, disabled=args.no_frame_cache))
    print(f"campaign '{sc.name}': {summary['runs']} runs ({summary['timing']['runs_flown']} flown now) "
          f"in {summary['timing']['wall_s']:.1f} s")
    width = max([len(f["label"]) for f in summary["figures"].values()] + [10])
    for f in summary["figures"].values():
        print(f"  {f['label']:<{width}s}  mean {format_figure(f['mean'], f['unit'])}, "
              f"95 % {format_figure(f['p95'], f['unit'])}")
    for name, e in summary.get("nees", {}).items():
        iv = e.get("chi2_95_interval")
        print(f"  {name + ' (' + str(e['dof']) + ' dof)':<{width}s}  mean {e['nees_mean']:.3f}"
              + (f", chi-square 95 % [{iv[0]:.3f}, {iv[1]:.3f}]" if iv else ""))
    print(f"wrote {Path(args.out) / 'campaign.json'} and {Path(args.out) / 'campaign.html'}")
    return 0


def register_campaign(sub) -> None:
    s = _add_parser(
        sub, "campaign", help="Monte Carlo over seeds (local processes or Dask)", func=_cmd_campaign,
        description="Fly a scenario over many seeds, each run into OUT/runs/seed_NNNN/, on a local process pool "
                    "or a Dask distributed cluster, and aggregate the main figures (mean, percentiles) and the "
                    "filter's NEES with its chi-square bounds into OUT/campaign.json and OUT/campaign.html. "
                    "Finished runs are kept: rerunning an interrupted campaign flies only the missing seeds.",
        epilog="examples:\n  oins campaign demo --runs 20 --duration 60 --out mc/demo\n"
               "  oins campaign demo --runs 20 --set imu.grade=mems --out mc/demo-mems\n"
               "  oins campaign demo --runs 200 --executor dask --scheduler tcp://10.0.0.5:8786 --out mc/big\n"
               "(with a remote scheduler the workers must see OUT at the same path)\n"
               "writes into --out: campaign.json, campaign.html, runs/seed_NNNN/ (each a run folder of oins fly, "
               "without report.html)")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--runs", type=_pos_int, default=None, help="number of runs: seeds 0..N-1")
    s.add_argument("--seeds", type=_seed_list, default=None, help="explicit seeds, e.g. 0,3,10-19")
    s.add_argument("--executor", choices=("local", "dask"), default="local", help="where runs execute")
    s.add_argument("--scheduler", default=None, help="Dask scheduler address (default: a LocalCluster)")
    s.add_argument("--workers", type=_pos_int, default=None, help="worker processes (default: CPU count)")
    s.add_argument("--out", type=Path, required=True, help="campaign folder")
    s.add_argument("--duration", type=positive_float, default=None, help="stop each run after S seconds")
    add_set_option(s)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--frame-cache", type=Path, default=None, metavar="DIR",
                   help="folder of cached rendered frames shared by the runs (default as for oins fly)")
    g.add_argument("--no-frame-cache", action="store_true", help="render every frame of every run")


# --- oins replay ---------------------------------------------------------------------------

def _cmd_replay(args) -> int:
    from oins.cliargs import tqdm_progress
    from oins.scenarios.replay import comparison_table, replay
    from oins.scenarios.runfiles import RunFolder

    old = RunFolder(args.run_dir).metrics if (args.run_dir / "metrics.json").is_file() else {}
    new = replay(args.run_dir, args.set, args.out, progress=tqdm_progress, frontend=args.frontend,
                 frame_cache=args.frame_cache, accept_terrain_change=args.accept_terrain_change)
    out = args.out if args.out is not None else args.run_dir / "replay"
    t = new["timing"]
    orig = t.get("original_wall_s")
    print(f"replayed {args.run_dir} ({new['duration_s']:.1f} s of flight) in {t['wall_s']:.1f} s wall"
          + (f" (the run took {orig:.1f} s)" if orig else "")
          + (f", with {' '.join(args.set)}" if args.set else ", nothing changed"))
    print(comparison_table(old, new))
    if args.frontend == "rerun":
        print(comparison_table(old, new, vision=True))
    print(f"wrote {out / 'metrics.json'} and the new estimate ({out / 'nav.csv'}, {out / 'estimate.tum'})")
    return 0


def register_replay(sub) -> None:
    from oins.cliargs import out_path

    s = _add_parser(
        sub, "replay", help="run the estimator again on a finished run's sensor logs", func=_cmd_replay,
        description="Run the filter again on the sensor logs a finished run recorded (imu, gnss, baro, radalt "
                    "and the front end's pixel measurements in features.parquet; scenario.json; replay.json), "
                    "without simulating or rendering. With nothing changed it reproduces the run's filter "
                    "figures bit for bit; with --set filter.KEY=VALUE it writes a new estimate and metrics and "
                    "prints old, new and delta of the main figures. By default the pixel tracks are those the "
                    "original filter steered; --frontend rerun runs the front end again, in the loop with the "
                    "replayed filter, on the run's frames read from the frame cache (nothing is rendered: a "
                    "missing frame refuses the replay), and then --set vision.KEY=VALUE works too. The truth "
                    "is regenerated for scoring only.",
        epilog="examples:\n  oins replay out/demo\n  oins replay out/demo --set filter.camera=false\n"
               "  oins replay out/demo --set filter.noise_assumption_scale=2 --out out/demo-k2\n"
               "  oins replay out/demo --frontend rerun --set vision.harris_k=0.06 --out out/demo-k06\n"
               "writes into OUT (default RUN_DIR/replay/): metrics.json, manifest.json, nav.csv, "
               "filter_rejections.csv,\n  estimate.tum, truth.tum, track.geojson, track.kml, scenario.json; "
               "with --frontend rerun also\n  features.parquet, landmarks.csv, landmarks.geojson")
    s.add_argument("run_dir", type=Path, help="finished run folder (holds metrics.json and the logs)")
    s.add_argument("--set", action="append", default=[], metavar="filter.KEY=VALUE",
                   help="override a [filter] key (with --frontend rerun also a [vision] key) of the run's scenario "
                        "(repeatable), e.g. --set filter.camera=false")
    s.add_argument("--out", type=out_path, default=None, help="output folder (default RUN_DIR/replay)")
    s.add_argument("--frontend", choices=("recorded", "rerun"), default="recorded",
                   help="the run's recorded tracks (default) or the front end rerun on its cached frames")
    s.add_argument("--frame-cache", type=Path, default=None, metavar="DIR",
                   help="with --frontend rerun: the folder of the run's cached frames (default: the one the run "
                        "used, from its metrics.json)")
    s.add_argument("--accept-terrain-change", action="store_true",
                   help="replay a run flown with other terrain or render code than this oins's (refused by "
                        "default where the replay rebuilds the onboard map: its frames showed other ground)")


# --- oins regress --------------------------------------------------------------------------

def _nav_seeds(text: str) -> list[int]:
    """``--nav-seeds``: ``none`` (no navigation runs) or seeds like ``0,1,2`` / ``0-4``."""
    return [] if text.strip().lower() == "none" else _seed_list(text)


def _cmd_regress(args) -> int:
    import json
    import sys

    from oins import io
    from oins.cliargs import tqdm_progress
    from oins.render.cache import FrameCache, resolve_cache_dir
    from oins.scenarios import regress as nav
    from oins.scenarios.preflight import check_scenario
    from oins.scenarios.schema import load_scenario
    from oins.vision import regress

    texts = args.set or []
    filt = [t for t in texts if t.strip().startswith("filter.")]
    sc = load_scenario(args.scenario)
    overrides = regress.parse_overrides([t for t in texts if t not in filt])
    regress.vision_config(sc, overrides)  # a bad --set is refused before any work

    def nav_scenario(vision_overrides: dict):
        sets = [f"vision.{k}={json.dumps(v)}" for k, v in vision_overrides.items()] + filt
        return load_scenario(args.scenario, sets)  # a bad filter.KEY is refused here, before any work

    cache_dir = resolve_cache_dir(None)
    cache = FrameCache(cache_dir) if cache_dir is not None else None
    if args.action == "record":
        seeds = list(nav.DEFAULT_SEEDS) if args.nav_seeds is None else args.nav_seeds
        dur = args.duration or 10.0
        nsc = nav_scenario(overrides) if seeds else None
        if nsc is not None and (nsc.filter is None or nsc.camera is None or not nsc.filter.camera):
            from oins.errors import InputError

            raise InputError(f"scenario '{sc.name}': the navigation regression needs [camera] and [filter] with "
                             f"camera = true (or --nav-seeds none for the front end only)")
        check_scenario(sc, "regress", dur)
        io.check_output(args.baseline, "--baseline", "file")
        extra = {}
        if seeds:
            extra["navigation"] = nav.record(nsc, seeds, dur, cache, tqdm_progress(f"navigation, {len(seeds)} seeds"))
        content = regress.record(sc, args.baseline, duration_s=dur, overrides=overrides, seed=args.seed,
                                 progress=tqdm_progress("front end"), extra=extra)
        print(f"recorded {args.baseline}: " + json.dumps(content["scores"]))
        if seeds:
            s = content["navigation"]["scores"]
            print("navigation over seeds " + ",".join(map(str, seeds)) + ": "
                  + ", ".join(f"{k} {v['mean']:.4g} +- {v['std']:.2g}" for k, v in s.items() if v["mean"] is not None))
        return 0
    base = regress.load_baseline(args.baseline)
    nav_base = base.get("navigation")
    if nav_base is not None:
        nav.check_baseline_section(nav_base, args.baseline)
        ov = dict(base.get("overrides") or {})
        ov.update(overrides)
        nsc = nav_scenario(ov)
    ok, text, _ = regress.check(sc, args.baseline, overrides=overrides, duration_s=args.duration, seed=args.seed,
                                progress=tqdm_progress("front end"))
    if nav_base is not None:
        cur = nav.fly_scores(nsc, nav_base["seeds"], float(nav_base["duration_s"]), cache,
                             tqdm_progress(f"navigation, {len(nav_base['seeds'])} seeds"))
        checks = nav.compare(nav_base, cur["values"])
        text += (f"\nnavigation: seeds {','.join(map(str, nav_base['seeds']))}, {nav_base['duration_s']:g} s, "
                 f"mean over seeds vs baseline +- {nav_base.get('k_sigma', nav.K_SIGMA):g} x std x sqrt(2/n)"
                 + (f", {' '.join(filt)}" if filt else "") + "\n" + regress.format_report(checks))
        ok = ok and all(c.ok for c in checks)
    else:
        text += "\nnavigation: not in this baseline (recorded with --nav-seeds none or by an older oins)"
    print(text, file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


def register_regress(sub) -> None:
    from oins.cliargs import nonneg_int, out_path

    s = _add_parser(
        sub, "regress", help="end-to-end regression: record a baseline of front-end and navigation scores, "
                             "or check one", func=_cmd_regress,
        description="record: render a short segment of the scenario and score the front end (tracks per frame, "
                    "match precision, track error, track length), and fly the whole pipeline (rendered frames, "
                    "the front end in the loop, the filter with camera rows) on a few seeds, storing each "
                    "navigation score's values, mean and seed-to-seed standard deviation. check: rerun both with "
                    "the baseline's settings plus --set, and exit 1 naming every score that regressed: the front "
                    "end against fixed tolerances, the navigation (mean over the same seeds) against "
                    "baseline mean + 3 std sqrt(2/n) (NEES on both sides).",
        epilog="examples:\n  oins regress record demo --baseline demo.json --duration 10\n"
               "  oins regress check demo --baseline demo.json --set max_per_cell=6\n"
               "  oins regress check demo --baseline demo.json --set filter.pixel_sigma_px=2\n"
               "writes: record writes the baseline JSON (--baseline); check writes nothing (runs in a temporary "
               "folder)")
    s.add_argument("action", choices=("record", "check"))
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--baseline", required=True, type=out_path, help="baseline JSON file")
    s.add_argument("--duration", type=positive_float, default=None,
                   help="seconds rendered and flown (record: default 10; check: the baseline's)")
    s.add_argument("--seed", type=nonneg_int, default=None,
                   help="seed of the front end's segment (default: the scenario's / the baseline's)")
    s.add_argument("--nav-seeds", type=_nav_seeds, default=None, metavar="SEEDS",
                   help="record: seeds of the navigation runs (default 0,1,2; 'none' for the front end only)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a [vision] key (repeatable), e.g. --set max_per_cell=6, or a [filter] key of "
                        "the navigation runs, --set filter.pixel_sigma_px=2")


REGISTER = [register_report, register_export, register_campaign, register_replay, register_regress]
