"""The ``oins`` command line.

Bad input (scenario files, options, data files) gives one clear line on stderr and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Callable, Sequence

from oins import __version__
from oins.cliargs import add_set_option
from oins.cliargs import nonneg_int as _nonneg_int
from oins.cliargs import out_path as _out_path
from oins.cliargs import positive_float as _positive_float
from oins.cliargs import tqdm_progress as _tqdm_progress
from oins.errors import OinsError

log = logging.getLogger("oins")


def _cmd_scenarios(args) -> int:
    from oins.errors import ScenarioError
    from oins.scenarios.schema import builtin_names, builtin_text, load_scenario

    names = builtin_names()
    if args.action == "show":
        if args.name is None:
            raise ScenarioError(f"oins scenarios show: name a built-in scenario ({', '.join(names)})")
        if args.name not in names:
            raise ScenarioError(f"oins scenarios show: no built-in scenario '{args.name}' (built-ins: {', '.join(names)})")
        sys.stdout.write(builtin_text(args.name))
        return 0
    if args.name is not None:
        raise ScenarioError(f"oins scenarios: unexpected {args.name!r} (oins scenarios show NAME prints one)")
    width = max(len(n) for n in names)
    for name in names:
        sc = load_scenario(name)
        print(f"{name:{width}s}  {sc.description}")
    return 0


def _cmd_trajectory(args) -> int:
    from oins import io
    from oins.scenarios.preflight import check_scenario
    from oins.scenarios.schema import load_scenario
    from oins.scenarios.trajectory import TRUTH_COLUMNS, generate, output_stride

    sc = load_scenario(args.scenario, args.set)
    spec = sc.route.spec()
    every = 1 if args.rate is None else output_stride(args.rate, spec.time_step_s, "--rate")
    check_scenario(sc, "trajectory", args.duration)  # before any work
    io.check_output(args.out, "--out", "file")
    tr = generate(spec, duration_s=args.duration, progress=_tqdm_progress("trajectory"))
    io.write_csv(args.out, TRUTH_COLUMNS, tr.table(every))
    print(f"wrote {args.out}: {len(tr.t_s[::every])} rows, {tr.t_s[-1]:.1f} s, {tr.distance_m() / 1000:.3f} km")
    return 0


def _cmd_validate(args) -> int:
    from oins.scenarios.preflight import check_scenario
    from oins.scenarios.schema import load_scenario

    sc = load_scenario(args.file, args.set)
    duration = sc.route.run_duration_s(args.duration)
    est = check_scenario(sc, "fly", duration)
    sections = [k for k in ("imu", "gnss", "baro", "radar_altimeter", "terrain", "camera", "vision", "filter")
                if getattr(sc, k, None) is not None]
    print(f"{args.file}: valid scenario '{sc.name}' ({', '.join(sections) or 'route only'}); "
          f"a run of {'the whole route' if duration is None else f'{duration:g} s'} would write about "
          f"{est.output_bytes / 1e6:.0f} MB")
    return 0


def _cmd_fly(args) -> int:
    from oins.render.cache import FrameCache, resolve_cache_dir
    from oins.scenarios.runner import fly
    from oins.scenarios.schema import load_scenario

    from oins.scenarios.runfiles import summary_table

    sc = load_scenario(args.scenario, args.set)
    recorded = None
    if args.trajectory is not None:  # read and smoothed before anything is written
        from oins.scenarios.recorded import load_recorded

        recorded = load_recorded(args.trajectory, sc, args.trajectory_columns)
    cache_dir = resolve_cache_dir(args.frame_cache, disabled=args.no_frame_cache)
    cache = None
    if cache_dir is not None and sc.camera is not None:
        option = "--frame-cache" if args.frame_cache is not None else "frame cache (OINS_FRAME_CACHE or the default)"
        cache = FrameCache(cache_dir, option=option)
    metrics = fly(sc, args.out, seed=args.seed, duration_s=args.duration, progress=_tqdm_progress,
                  truth_rate_hz=args.truth_rate, frame_cache=cache, overrides=args.set, trajectory=recorded)
    out = Path(args.out)
    print(f"flew '{sc.name}' (seed {metrics['seed']}): {metrics['duration_s']:.1f} s, "
          f"{metrics['distance_m'] / 1000:.2f} km in {metrics['timing']['wall_s']:.1f} s wall")
    fc = metrics.get("timing", {}).get("frame_cache")
    if fc and fc.get("dir"):
        print(f"frame cache {fc['dir']}: {fc['hits']} hits, {fc['misses']} rendered")
    print(summary_table(metrics))
    print(f"report: {out / 'report.html'} (figures: {out / 'metrics.json'})")
    return 0


class _Parser(argparse.ArgumentParser):
    """Bad options give one line on stderr (and exit status 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


#: Sub-command registry: name -> (help, add-arguments function, handler). Subsystems add theirs.
def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="oins", description="Optical-inertial navigation simulator")
    p.add_argument("--version", action="version", version=f"oins {__version__}")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("scenarios", help="list the built-in scenarios, or print one (show NAME)")
    s.add_argument("action", nargs="?", choices=("show",), help="show: print a built-in scenario's TOML")
    s.add_argument("name", nargs="?", default=None, help="built-in scenario name (with show)")
    s.set_defaults(func=_cmd_scenarios)

    s = sub.add_parser("validate", help="check a scenario file and the files it names, without flying")
    s.add_argument("file", help="scenario TOML file (or a built-in name)")
    s.add_argument("--duration", type=_positive_float, default=None, help="check a run of S seconds (default: "
                   "the route's)")
    add_set_option(s)
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser("trajectory", help="write the truth trajectory of a scenario")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--out", required=True, type=_out_path, help="output CSV")
    s.add_argument("--rate", type=_positive_float, default=None, help="output rate, Hz (default: every step)")
    s.add_argument("--duration", type=_positive_float, default=None, help="stop after S seconds")
    add_set_option(s)
    s.set_defaults(func=_cmd_trajectory)

    s = sub.add_parser("fly", help="run the whole pipeline on a scenario")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--out", required=True, type=_out_path, help="output folder")
    s.add_argument("--seed", type=_nonneg_int, default=None, help="random seed (default: the scenario's)")
    s.add_argument("--duration", type=_positive_float, default=None,
                   help="stop after S seconds (capped by the scenario's [route] duration_s)")
    s.add_argument("--truth-rate", type=_positive_float, default=10.0, help="truth.csv rate, Hz (default 10)")
    add_set_option(s)
    g = s.add_mutually_exclusive_group()
    g.add_argument("--frame-cache", type=Path, default=None, metavar="DIR",
                   help="folder of cached rendered frames shared by runs (default: $OINS_FRAME_CACHE, "
                        "else $XDG_CACHE_HOME/oins/frames or ~/.cache/oins/frames)")
    g.add_argument("--no-frame-cache", action="store_true", help="render every frame, read and write no cache")
    s.add_argument("--trajectory", type=Path, default=None,
                   help="fly a recorded trajectory (CSV: time, lat, lon, h, roll, pitch, heading) instead of "
                        "the route's waypoints")
    s.add_argument("--trajectory-columns", default=None, metavar="KEY=COLUMN[:UNIT],...",
                   help="name the --trajectory columns (keys t, lat, lon, h, roll, pitch, heading; units s, ms, "
                        "deg, rad, m, ft), e.g. t=GPS_TIME:s,h=ALT:ft")
    s.set_defaults(func=_cmd_fly)

    for register in EXTRA_COMMANDS:
        register(sub)
    for name, sp in sub.choices.items():
        # `oins fly demo -v`: the option after the sub-command too (SUPPRESS keeps the top-level count)
        sp.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                        help="more log output (-vv for debug)")
        desc, epilog = HELP.get(name, (None, None))
        if sp.description is None and desc is not None:
            sp.description = desc
        if sp.epilog is None and epilog is not None:
            sp.epilog = epilog
        sp.formatter_class = argparse.RawDescriptionHelpFormatter
    return p


#: Description and epilog (examples, files written) of the sub-commands that do not set their own.
HELP: dict[str, tuple[str, str]] = {
    "scenarios": ("List the built-in scenarios with what each tests, or print one's TOML (a starting point for "
                  "your own scenario file).",
                  "examples:\n  oins scenarios\n  oins scenarios show demo > my-flight.toml\n"
                  "writes: nothing (prints to stdout)"),
    "validate": ("Check a scenario file as `oins fly` would before any work: every key and type, almanacs, DEM and "
                 "orthophoto files, start time against the almanacs, memory, time and disk estimates. Prints one "
                 "line; bad input gives one line naming the file and key, exit 2.",
                 "examples:\n  oins validate my-flight.toml\n  oins validate my-flight.toml --set imu.grade=mems "
                 "--duration 600\nwrites: nothing"),
    "trajectory": ("Fly a scenario's route with the waypoint generator and write the truth trajectory (time, "
                   "position, velocity, attitude, specific force and rates) as CSV.",
                   "example:\n  oins trajectory seed-male --out truth.csv --rate 10\n"
                   "writes: the CSV given by --out (columns oins.scenarios.trajectory.TRUTH_COLUMNS)"),
    "fly": ("Run the whole pipeline on a scenario: truth, IMU, GNSS, baro, radar altimeter, rendered frames, the "
            "front end and the tightly coupled filter in one time-ordered loop; ends with a table of the main "
            "figures.",
            "examples:\n  oins fly demo --out out/demo\n  oins fly demo --out out/d --duration 60 --seed 3 --set "
            "imu.grade=mems\n  oins fly demo --out out/t --trajectory flight.csv\n"
            "writes into --out: metrics.json, manifest.json, report.html, truth.csv, scenario.json, replay.json,\n"
            "  imu/gnss/baro/radalt/features.parquet, free_inertial.csv, gnss_truth.csv, spp.csv, "
            "ins_minus_gnss.csv,\n  nav.csv, filter_rejections.csv, estimate.tum, truth.tum, track.geojson, "
            "track.kml, frames/ (previews)"),
    "render": ("Render one camera frame of a scenario at a scenario time from the true pose (off-screen, "
               "OSMesa), optionally with its z-depth.",
               "examples:\n  oins render demo --time 120 --out frame.png --depth depth.npy\n"
               "  oins render demo --time 120 --width 1920 --height 1280 --out tv.png\n"
               "writes: the image given by --out (.png/.jpg) and, with --depth, a float32 .npy (m, 0 = sky)"),
    "dataset": ("Render a scenario into an EuRoC/ASL dataset with exact ground truth (frames, depth maps, "
                "poses, ideal IMU, pixel correspondences between frame pairs); an interrupted run resumes.",
                "example:\n  oins dataset demo --out DS --duration 10\n"
                "writes into --out: mav0/cam0/{data/*.png, depth/*.tiff, data.csv, sensor.yaml, poses.csv}, "
                "mav0/imu0/data.csv,\n  mav0/state_groundtruth_estimate0/data.csv, correspondences/*.csv, "
                "dataset.json (last)"),
    "detectors": ("Score keypoint detectors on a dataset made by `oins dataset`: repeatability, localization "
                  "error, matching score and mean matching accuracy at 1/3/5 px; prints a ranked table.",
                  "example:\n  oins detectors DS --detectors harris,orb,sift --out report\n"
                  "writes into --out: detectors.json, detectors.png"),
    "terrain": ("Terrain tools: `oins terrain export` writes the scenario's terrain tiles along its route (or a "
                "lat/lon box) as a mesh to open in Blender or MeshLab.",
                "examples:\n  oins terrain export demo --out terrain.glb\n"
                "  oins terrain export demo --out box.ply --bounds 45.0,45.0,45.05,45.1\n"
                "writes: the mesh given by --out (.glb textured, .ply/.obj with vertex colours), local ENU metres"),
}


#: Functions ``register(subparsers)`` that add further sub-commands (render, dataset, ...).
EXTRA_COMMANDS: list[Callable] = []


def _register_render(sub) -> None:  # issue 5: `oins render`
    from oins.render.cli import register

    register(sub)


EXTRA_COMMANDS.append(_register_render)


def _register_terrain(sub) -> None:  # issue 12: `oins terrain export`
    from oins.terrain.cli import register

    register(sub)


EXTRA_COMMANDS.append(_register_terrain)


def _register_vision(sub) -> None:  # issue 6: `oins dataset`, `oins detectors`, `oins regress`
    from oins.vision.cli import REGISTER

    for register in REGISTER:
        register(sub)


EXTRA_COMMANDS.append(_register_vision)


def _register_outputs(sub) -> None:  # issue 11: `oins report`, `oins export`, `oins campaign`
    from oins.cli_commands import REGISTER

    for register in REGISTER:
        register(sub)


EXTRA_COMMANDS.append(_register_outputs)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if level > logging.INFO:  # without a terminal the progress bars become a few INFO lines: show them
        logging.getLogger("oins.progress").setLevel(logging.INFO)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    previous = signal.signal(signal.SIGTERM, _terminate) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        return args.func(args)
    except OinsError as exc:
        print(f"oins: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"oins: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Terminated:
        print("oins: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("oins: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that a run stops the same way (its manifest says interrupted)."""


def _terminate(signum, frame):
    raise Terminated()


if __name__ == "__main__":
    sys.exit(main())
