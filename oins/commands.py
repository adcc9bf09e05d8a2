"""Sub-commands that read or multiply runs: ``oins report``, ``oins export``, ``oins campaign``.

Registered into :mod:`oins.cli` through its ``EXTRA_COMMANDS`` (each a separate function).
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
        epilog="example: oins report out/demo    (writes out/demo/report.html)")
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
        epilog="example: oins export out/demo --csv --out out/demo-csv")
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
               "(with a remote scheduler the workers must see OUT at the same path)")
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


REGISTER = [register_report, register_export, register_campaign]
