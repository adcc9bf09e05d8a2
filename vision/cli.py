"""Sub-commands of the vision subsystem: ``oins dataset``, ``oins detectors``.

Registered in :data:`oins.cli.EXTRA_COMMANDS`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from oins import io
from oins.cliargs import add_set_option
from oins.cliargs import nonneg_int as _nonneg_int
from oins.cliargs import number as _number
from oins.cliargs import out_path as _out_path
from oins.cliargs import positive_float as _positive_float
from oins.cliargs import tqdm_progress as _progress


# -- oins dataset ------------------------------------------------------------------------------


def _cmd_dataset(args) -> int:
    from oins.scenarios.schema import load_scenario
    from oins.vision.dataset import generate_dataset, parse_pairs

    sc = load_scenario(args.scenario, args.set)
    info = generate_dataset(sc, args.out, duration_s=args.duration, seed=args.seed,
                            pair_gaps=parse_pairs(args.pairs), grid_step_px=args.grid_step,
                            max_frames=args.frames or 0, progress=_progress("dataset"))
    print(f"wrote {args.out}: {info['frames']} frames {info['width_px']}x{info['height_px']} at "
          f"{info['frame_rate_hz']:g} Hz, {len(info['pairs'])} pairs with correspondences")
    return 0


def register_dataset(sub) -> None:
    s = sub.add_parser("dataset", help="render a scenario into an EuRoC/ASL dataset with exact ground truth")
    s.add_argument("scenario", help="built-in scenario name or path to a TOML file")
    s.add_argument("--out", required=True, type=_out_path, help="dataset folder (rerun to resume)")
    s.add_argument("--duration", type=_positive_float, default=None, help="stop after S seconds")
    s.add_argument("--frames", type=_nonneg_int, default=None, help="at most N frames (0 = all)")
    s.add_argument("--seed", type=_nonneg_int, default=None, help="run seed (default: the scenario's)")
    s.add_argument("--pairs", default="1,2", help="frame gaps of the correspondence pairs (default 1,2)")
    s.add_argument("--grid-step", type=_number(int, 1), default=16, help="pixel grid of the correspondences (default 16)")
    add_set_option(s)
    s.set_defaults(func=_cmd_dataset)


# -- oins detectors ----------------------------------------------------------------------------


def format_table(report: dict) -> str:
    rows = [f"{'rank':>4s} {'detector':12s} {'repeat.':>8s} {'loc.err':>8s} {'M.score':>8s} "
            f"{'MMA@1':>6s} {'MMA@3':>6s} {'MMA@5':>6s} {'kp/img':>7s}"]

    def f(x, w=8, p=3):
        return f"{'-':>{w}s}" if x is None or x != x else f"{x:{w}.{p}f}"

    for i, name in enumerate(report["ranking"], 1):
        a = report["detectors"][name]
        mma = a.get("mma", {})
        kp = 0.5 * ((a.get("n1") or 0) + (a.get("n2") or 0))
        rows.append(f"{i:4d} {name:12s} {f(a.get('repeatability'))} {f(a.get('localization_error_px'))} "
                    f"{f(a.get('matching_score'))} {f(mma.get('1'), 6)} {f(mma.get('3'), 6)} {f(mma.get('5'), 6)} "
                    f"{kp:7.0f}")
    for name, why in report.get("skipped", {}).items():
        rows.append(f"   - {name:12s} skipped: {why}")
    return "\n".join(rows)


def write_plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = report["ranking"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    rep = [report["detectors"][n].get("repeatability") or 0 for n in names]
    ms = [report["detectors"][n].get("matching_score") or 0 for n in names]
    x = range(len(names))
    axes[0].bar([i - 0.2 for i in x], rep, 0.4, label="repeatability @ %g px" % report["eps_px"])
    axes[0].bar([i + 0.2 for i in x], ms, 0.4, label="matching score")
    axes[0].set_xticks(list(x), names, rotation=30)
    axes[0].set_ylim(0, 1)
    axes[0].legend()
    for n in names:
        mma = report["detectors"][n].get("mma", {})
        ts = sorted(mma, key=float)
        axes[1].plot([float(t) for t in ts], [mma[t] for t in ts], marker="o", label=n)
    axes[1].set_xlabel("threshold, px")
    axes[1].set_ylabel("mean matching accuracy")
    axes[1].set_ylim(0, 1)
    axes[1].legend()
    fig.suptitle(f"oins detectors: {report['pairs']} pairs")
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def _cmd_detectors(args) -> int:
    from oins.vision import detectors as det
    from oins.vision.dataset import Dataset
    from oins.vision.evaluation import evaluate_dataset

    ds = Dataset(args.dataset)  # opens every file the evaluation will read
    names = det.parse_list(args.detectors)
    out = Path(args.out)
    io.check_output(out, "--out", "folder")
    report = evaluate_dataset(ds, names, n_max=args.max_keypoints, eps_px=args.eps, progress=_progress("detectors"))
    report["dataset"] = str(args.dataset)
    print(format_table(report))
    io.write_json(out / "detectors.json", report)
    write_plot(report, out / "detectors.png")
    print(f"report: {out / 'detectors.json'}, {out / 'detectors.png'}")
    return 0


def register_detectors(sub) -> None:
    from oins.vision.detectors import DETECTORS

    s = sub.add_parser("detectors", help="evaluate keypoint detectors on a dataset made by `oins dataset`")
    s.add_argument("dataset", type=Path, help="dataset folder")
    s.add_argument("--detectors", default=",".join(DETECTORS), help=f"comma-separated (default {','.join(DETECTORS)})")
    s.add_argument("--out", type=_out_path, default=Path("report"), help="report folder (default ./report)")
    s.add_argument("--max-keypoints", type=_number(int, 1), default=500, help="keypoints per image (default 500)")
    s.add_argument("--eps", type=_positive_float, default=3.0, help="correctness threshold, px (default 3)")
    s.set_defaults(func=_cmd_detectors)


# ``oins regress`` (front end + navigation) is registered by :mod:`oins.commands`: its navigation
# half flies whole runs (oins.scenarios), which the vision subsystem does not import.
REGISTER = [register_dataset, register_detectors]
