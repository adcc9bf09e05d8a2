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
from oins.errors import InputError
from oins.vision.splits import SPLITS


def parse_budgets(text: str) -> tuple[int, ...]:
    """``"300,1000"`` -> (300, 1000): keypoint budgets per image."""
    try:
        budgets = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        budgets = ()
    if not budgets or min(budgets) < 1:
        raise InputError(f"--budgets: expected comma-separated positive integers, got {text!r}")
    return budgets


# -- oins dataset ------------------------------------------------------------------------------


def _cmd_dataset(args) -> int:
    from oins.scenarios.schema import load_scenario
    from oins.vision.dataset import generate_dataset, parse_pairs

    sc = load_scenario(args.scenario, args.set)
    info = generate_dataset(sc, args.out, duration_s=args.duration, seed=args.seed,
                            pair_gaps=parse_pairs(args.pairs), grid_step_px=args.grid_step,
                            max_frames=args.frames or 0, progress=_progress("dataset"), split=args.split)
    print(f"wrote {args.out}: {info['frames']} frames {info['width_px']}x{info['height_px']} at "
          f"{info['frame_rate_hz']:g} Hz, {len(info['pairs'])} pairs with correspondences (split {info['split']})")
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
    s.add_argument("--split", choices=SPLITS, default="sequence",
                   help="sequence (route frames, --pairs apart; default), viewpoint (each route frame with views from "
                        "other ranges, banks, overlaps) or illumination (the same poses at other hours and seasons)")
    add_set_option(s)
    s.set_defaults(func=_cmd_dataset)


# -- oins detectors ----------------------------------------------------------------------------


def _table(ranking: list[str], detectors: dict, budget: int) -> list[str]:
    rows = [f"{'rank':>4s} {'detector':12s} {'kp/img':>7s} {'repeat.':>8s} {'loc.err':>8s} {'M.score':>8s} "
            f"{'MMA@1':>6s} {'MMA@3':>6s} {'MMA@5':>6s} {'mAP':>6s}"]

    def f(x, w=8, p=3):
        return f"{'-':>{w}s}" if x is None or x != x else f"{x:{w}.{p}f}"

    for i, name in enumerate(ranking, 1):
        a = detectors[name]
        mma = a.get("mma", {})
        kp = 0.5 * ((a.get("kp1") or 0) + (a.get("kp2") or 0))  # returned, of the budget
        short = "" if kp >= budget - 0.5 else " (below budget)"
        rows.append(f"{i:4d} {name:12s} {kp:7.0f} {f(a.get('repeatability'))} {f(a.get('localization_error_px'))} "
                    f"{f(a.get('matching_score'))} {f(mma.get('1'), 6)} {f(mma.get('3'), 6)} {f(mma.get('5'), 6)} "
                    f"{f(a.get('map'), 6)}{short}")
    return rows


def format_table(report: dict) -> str:
    """Per split and budget: the detectors ranked by repeatability, with keypoints returned per
    image, localization error, matching score, MMA at 1/3/5 px and mAP."""
    rows = []
    splits = report.get("splits") or {"sequence": {str(report.get("max_keypoints", 0)): report}}
    for sp, by_budget in splits.items():
        for budget, rep in by_budget.items():
            n = next(iter(rep["detectors"].values()), {}).get("pairs", 0)
            rows.append(f"split {sp}, budget {budget} keypoints per image, {n} pairs, eps {report['eps_px']:g} px:")
            rows += _table(rep["ranking"], rep["detectors"], int(budget))
            rows.append("")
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
    mp = [report["detectors"][n].get("map") or 0 for n in names]
    axes[0].bar([i - 0.27 for i in x], rep, 0.27, label="repeatability @ %g px" % report["eps_px"])
    axes[0].bar(list(x), ms, 0.27, label="matching score")
    axes[0].bar([i + 0.27 for i in x], mp, 0.27, label="mAP")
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
    fig.suptitle(f"oins detectors: {report['pairs']} pairs, {report['max_keypoints']} keypoints per image")
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def _cmd_detectors(args) -> int:
    from oins.vision import detectors as det
    from oins.vision.dataset import Dataset
    from oins.vision.evaluation import evaluate_dataset

    budgets = (args.max_keypoints,) if args.max_keypoints else parse_budgets(args.budgets)
    names = det.parse_list(args.detectors)
    ds = Dataset(args.dataset)  # opens every file the evaluation will read
    out = Path(args.out)
    io.check_output(out, "--out", "folder")
    report = evaluate_dataset(ds, names, budgets=budgets, eps_px=args.eps, progress=_progress("detectors"))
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
    s.add_argument("--budgets", default="300,1000",
                   help="keypoint budgets per image, comma-separated (default 300,1000: every detector's top k)")
    s.add_argument("--max-keypoints", type=_number(int, 1), default=None, help="one budget (same as --budgets N)")
    s.add_argument("--eps", type=_positive_float, default=3.0, help="correctness threshold, px (default 3)")
    s.set_defaults(func=_cmd_detectors)


# ``oins regress`` (front end + navigation) is registered by :mod:`oins.cli_commands`: its navigation
# half flies whole runs (oins.scenarios), which the vision subsystem does not import.
REGISTER = [register_dataset, register_detectors]
