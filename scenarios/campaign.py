"""Monte Carlo campaigns: one scenario flown over many seeds, on a process pool or on Dask.

``run_campaign`` flies each seed into ``OUT/runs/seed_NNNN/`` (an ordinary run folder; a run
is finished when its ``metrics.json`` exists, so an interrupted campaign resumes and flies
only the missing seeds), then aggregates in seed order (the figures do not depend on the
executor or the order in which runs finished) into ``OUT/campaign.json`` and plots them in
``OUT/campaign.html``.

Aggregates: for every main figure (:data:`oins.scenarios.runfiles.MAIN_FIGURES`) the mean,
standard deviation, min, max and the 5/50/95 % percentiles over runs; for the filter's NEES

- ``nees_mean`` over runs (each run's mean over its K epochs) against the chi-square 95 %
  interval of the mean of ``runs x K`` independent ``chi2(dof)`` draws,
  ``[chi2.ppf(0.025, dof R K), chi2.ppf(0.975, dof R K)] / (R K)``: a filter that is
  consistent at every epoch is inside it; successive epochs are correlated, so it is an
  optimistic (narrow) interval;
- the average NEES over runs at every epoch (from ``nav.csv``) against
  ``chi2.ppf([0.025, 0.975], dof R) / R`` (Bar-Shalom's ANEES test), with the share of
  epochs inside (95 % expected) and its mean over the epochs, for the whole 9-dof NEES and
  for each 3-dof block (position, velocity, attitude: the ``nees_*`` columns of ``nav.csv``).

``OUT/campaign_spec.json`` records the scenario and settings the runs were flown with; a
rerun into the same folder with another scenario or settings is refused (exit 2) instead of
mixing runs of two campaigns.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from oins import io
from oins.errors import InputError, ValidationError
from oins.scenarios.runfiles import MAIN_FIGURES, WHOLE_NEES, RunFolder, nees_entries, pick, whole_nees

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")
#: Percentiles reported for every aggregated figure.
PERCENTILES = (5, 50, 95)


def run_dir(out_dir: Path, seed: int) -> Path:
    return Path(out_dir) / "runs" / f"seed_{seed:04d}"


def is_finished(path: Path) -> bool:
    """A run is finished when its ``metrics.json`` (written last, atomically) exists."""
    return (Path(path) / "metrics.json").is_file()


def fly_one(scenario, seed: int, out: str, duration_s: float | None, truth_rate_hz: float = 10.0,
            overrides: list[str] | None = None, frame_cache: str | None = None) -> dict:
    """Fly one seed of a campaign (runs in a worker process). Returns its metrics."""
    import os as _os

    _os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from oins.scenarios.runner import fly

    return fly(scenario, out, seed=seed, duration_s=duration_s, truth_rate_hz=truth_rate_hz, report=False,
               overrides=overrides, frame_cache=frame_cache)


def _spec(scenario, duration_s, truth_rate_hz) -> dict:
    text = scenario.model_dump_json()
    return {"scenario": scenario.name, "scenario_sha1": hashlib.sha1(text.encode()).hexdigest(),
            "duration_s": duration_s, "truth_rate_hz": truth_rate_hz}


def check_spec(out_dir: Path, spec: dict) -> None:
    """Refuse to resume a campaign folder that holds runs of other settings."""
    p = Path(out_dir) / "campaign_spec.json"
    if not p.is_file():
        return
    try:
        old = json.loads(p.read_text(encoding="utf-8"))
    except ValueError:
        raise InputError(f"{p}: not a campaign spec (malformed JSON); use another --out") from None
    diff = [k for k in spec if old.get(k) != spec[k]]
    if diff:
        raise InputError(f"{out_dir}: holds a campaign of other settings ({', '.join(diff)} differ: "
                         f"{old.get(diff[0])!r} there, {spec[diff[0]]!r} now); use another --out")


def run_campaign(scenario, out_dir: str | Path, seeds: Sequence[int], executor: str = "local",
                 scheduler: str | None = None, workers: int | None = None, duration_s: float | None = None,
                 truth_rate_hz: float = 10.0, progress: Callable[[int, int], None] | None = None,
                 overrides: Sequence[str] | None = None, frame_cache: str | Path | None = None) -> dict:
    """Fly ``scenario`` for every seed in ``seeds`` (missing runs only) and aggregate.

    Parameters
    ----------
    scenario : oins.scenarios.schema.Scenario
    out_dir : campaign folder (``runs/seed_NNNN/``, ``campaign.json``, ``campaign.html``)
    seeds : distinct non-negative integers
    executor : ``"local"`` (a process pool of ``workers``) or ``"dask"`` (``scheduler`` address,
        or a ``LocalCluster`` of ``workers`` processes when none is given)
    progress : called ``progress(done, total)`` as runs finish
    overrides : the ``--set`` texts ``scenario`` was loaded with (recorded in each run's metrics)
    frame_cache : folder of cached rendered frames shared by the runs (:mod:`oins.render.cache`;
        concurrent runs may share it), or None

    Returns the ``campaign.json`` contents.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValidationError("--runs", "at least one run", 0)
    if len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValidationError("--seeds", "distinct non-negative integers", seeds)
    if executor not in EXECUTORS:
        raise ValidationError("--executor", " or ".join(EXECUTORS), executor)
    if scheduler is not None and executor != "dask":
        raise ValidationError("--scheduler", "only with --executor dask", scheduler)
    if duration_s is not None and not duration_s > 0:
        raise ValidationError("--duration", "a positive number of seconds", duration_s)
    out_dir = Path(out_dir)
    spec = _spec(scenario, duration_s, truth_rate_hz)
    check_spec(out_dir, spec)
    out_dir.mkdir(parents=True, exist_ok=True)
    io.write_json(out_dir / "campaign_spec.json", spec)
    todo = [s for s in seeds if not is_finished(run_dir(out_dir, s))]
    log.info("campaign %s: %d runs, %d to fly (%d finished before)", scenario.name, len(seeds), len(todo),
             len(seeds) - len(todo))
    t0 = time.perf_counter()
    done = len(seeds) - len(todo)
    if progress:
        progress(done, len(seeds))
    if todo:
        cache = None if frame_cache is None or scenario.camera is None else str(frame_cache)
        args = [(scenario, s, str(run_dir(out_dir, s)), duration_s, truth_rate_hz, list(overrides or []), cache)
                for s in todo]
        runner = _run_local if executor == "local" else _run_dask
        for _ in runner(args, workers, scheduler):
            done += 1
            if progress:
                progress(done, len(seeds))
    wall = time.perf_counter() - t0
    summary = aggregate(out_dir, seeds, scenario.name)
    summary["timing"] = {"wall_s": wall, "runs_flown": len(todo), "executor": executor}
    io.write_json(out_dir / "campaign.json", summary)
    write_campaign_html(out_dir, summary)
    return summary


def die_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """Process-pool initializer: a daemon thread that ends this worker (``os._exit``) as soon as
    its parent is no longer ``parent_pid`` (the campaign was killed; its run folders resume)."""
    import threading

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, name="oins-parent-watch", daemon=True).start()


def _run_local(args, workers, _scheduler):
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = workers or min(len(args), os.cpu_count() or 1)
    # spawn: a fresh interpreter per worker (no forked OpenGL / thread state), and one per run
    # (max_tasks_per_child): a run's peak memory is its own, not raised by the runs flown before it
    # in the same process (the whole seed-male: 1.40 GB flown first, 2.20 GB flown second; the
    # runs' timing.process_runs); each worker ends itself when the campaign process is gone
    # (killed with SIGKILL, its pool cannot stop them)
    with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                             initargs=(os.getpid(),), max_tasks_per_child=1) as pool:
        futures = [pool.submit(fly_one, *a) for a in args]
        for f in as_completed(futures):
            yield f.result()


def _run_dask(args, workers, scheduler):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--executor dask needs dask.distributed (pip install 'oins[dask]')") from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or min(len(args), os.cpu_count() or 1), threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        futures = [client.submit(fly_one, *a, key=f"oins-{a[0].name}-seed-{a[1]}", pure=False) for a in args]
        for f in as_completed(futures):
            yield f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _stats(values: np.ndarray) -> dict:
    v = np.asarray(values, float)
    out = {"runs": int(len(v)), "mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
           "min": float(np.min(v)), "max": float(np.max(v))}
    for p in PERCENTILES:
        out[f"p{p}"] = float(np.percentile(v, p))
    return out


def aggregate(out_dir: Path, seeds: Sequence[int], name: str) -> dict:
    """The campaign's figures from its finished run folders, in seed order."""
    from scipy.stats import chi2

    runs = [RunFolder(run_dir(out_dir, s)) for s in seeds]
    missing = [s for s, r in zip(seeds, runs) if not r.metrics]
    if missing:
        raise InputError(f"{out_dir}: runs of seeds {missing[:5]} did not finish")
    figures = {}
    for f in MAIN_FIGURES:
        vals = [pick(r.metrics, *f.paths) for r in runs]
        vals = [v for v in vals if v is not None]
        if vals:
            figures[f.key] = {"label": f.label, "unit": f.unit, **_stats(np.array(vals))}
    summary = {"scenario": name, "runs": len(seeds), "seeds": list(seeds), "figures": figures}
    # NEES: each run's mean over its epochs, against the chi-square interval of R K draws
    nees = {}
    per_run = [nees_entries(r.metrics) for r in runs]
    names = sorted({n for entries in per_run for n, _, _ in entries})
    for nm in names:
        vals, dofs = [], set()
        for entries in per_run:
            for n, v, d in entries:
                if n == nm:
                    vals.append(v)
                    dofs.add(d)
        if len(vals) != len(runs) or len(dofs) != 1:
            continue
        dof = dofs.pop()
        epochs = [pick(r.metrics, "filter.epochs", "filter.rows") for r in runs]
        k = int(min(epochs)) if all(e is not None for e in epochs) else None
        entry = {"dof": dof, "nees_mean": float(np.mean(vals)), "per_run": _stats(np.array(vals))}
        if k:
            n_draws = len(runs) * k
            lo, hi = chi2.ppf([0.025, 0.975], dof * n_draws) / n_draws
            entry.update({"epochs": k, "chi2_95_interval": [float(lo), float(hi)],
                          "inside": bool(lo <= entry["nees_mean"] <= hi)})
        nees[nm] = entry
    whole = next((n for n in nees if n in WHOLE_NEES), None)
    for nm in nees:
        a = _anees(runs, "nees" if nm == whole else nm, nees[nm]["dof"])
        if a is not None:
            nees[nm]["anees"] = a["summary"]
    summary["nees"] = nees
    return summary


def _anees(runs: list[RunFolder], column: str = "nees", dof: int | None = None) -> dict | None:
    """Average NEES over runs at every epoch of ``nav.csv`` column ``column`` (epochs common to
    all runs; ``dof`` default: the 9 of the whole NEES), with Bar-Shalom's two-sided 95 % bounds
    ``chi2(dof R) / R``; ``summary["mean"]`` is its average over the epochs."""
    from scipy.stats import chi2

    tabs = [r.table("nav") for r in runs]
    if any(t is None or column not in t or "t_s" not in t for t in tabs) or len(runs) < 2:
        return None
    n = min(len(t) for t in tabs)
    t = tabs[0]["t_s"][:n]
    if any(not np.allclose(x["t_s"][:n], t) for x in tabs):
        return None
    if dof is None:
        whole = whole_nees(runs[0].metrics)
        dof = whole[2] if whole else 9
    values = np.mean([x[column][:n] for x in tabs], axis=0)
    R = len(runs)
    lo, hi = chi2.ppf([0.025, 0.975], dof * R) / R
    inside = (values >= lo) & (values <= hi)
    return {"t_s": t, "anees": values, "bounds": (float(lo), float(hi)),
            "summary": {"epochs": int(n), "bounds_95": [float(lo), float(hi)],
                        "inside_fraction": float(np.mean(inside)), "mean": float(np.mean(values))}}


def write_campaign_html(out_dir: Path, summary: dict) -> Path:
    """``campaign.html``: the figures' table, their spread over runs, and the NEES tests."""
    from oins.scenarios.report import Page, new_figure

    out_dir = Path(out_dir)
    page = Page()
    page.h2("Figures over runs")
    rows = []
    for f in summary["figures"].values():
        rows.append((f["label"], f["unit"], f"{f['mean']:.4g}", f"{f['std']:.3g}", f"{f['p5']:.4g}",
                     f"{f['p50']:.4g}", f"{f['p95']:.4g}", f"{f['max']:.4g}"))
    page.table(rows, header=("figure", "unit", "mean", "std", "5 %", "50 %", "95 %", "max"))
    runs = [RunFolder(run_dir(out_dir, s)) for s in summary["seeds"]]
    keys = [k for k in summary["figures"] if k.startswith("filter_") or k.startswith("free_inertial")]
    if keys:
        fig = new_figure(11, 2.2 * math.ceil(len(keys) / 3))
        axes = fig.subplots(math.ceil(len(keys) / 3), 3, squeeze=False).ravel()
        for ax, k in zip(axes, keys):
            f = next(x for x in MAIN_FIGURES if x.key == k)
            vals = [pick(r.metrics, *f.paths) for r in runs]
            vals = [v for v in vals if v is not None]
            ax.hist(vals, bins=max(5, min(30, len(vals) // 2)), color="C0")
            ax.set_title(f"{f.label}, {f.unit}".rstrip(", "), fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in axes[len(keys):]:
            ax.axis("off")
        fig.subplots_adjust(hspace=0.5)
        page.plot(fig, "distribution of the main figures over the runs")
    nees = summary.get("nees", {})
    if nees:
        page.h2("NEES")
        rows = []
        for nm, e in nees.items():
            iv = e.get("chi2_95_interval")
            an = e.get("anees")
            rows.append((nm, e["dof"], f"{e['nees_mean']:.3f}", f"[{iv[0]:.3f}, {iv[1]:.3f}]" if iv else "",
                         "yes" if e.get("inside") else "no" if iv else "",
                         f"[{an['bounds_95'][0]:.3f}, {an['bounds_95'][1]:.3f}]" if an else "",
                         f"{100 * an['inside_fraction']:.1f} %" if an else ""))
        page.table(rows, header=("NEES", "dof", "mean over runs and epochs", "chi-square 95 % (independent epochs)",
                                 "inside", f"average over {len(runs)} runs: 95 % bounds per epoch",
                                 "epochs inside"))
        a = _anees(runs)
        if a is not None:
            fig = new_figure(11, 3)
            ax = fig.subplots()
            ax.semilogy(a["t_s"], a["anees"], lw=0.9, label=f"average NEES over {len(runs)} runs")
            for b in a["bounds"]:
                ax.axhline(b, color="k", ls="--", lw=0.8)
            ax.set_xlabel("t, s")
            ax.set_ylabel("ANEES")
            ax.legend(fontsize=8)
            page.plot(fig, f"average NEES per epoch with its chi-square 95 % bounds: inside at "
                           f"{100 * a['summary']['inside_fraction']:.1f} % of the epochs (95 % expected)")
    title = f"oins campaign: {summary['scenario']}, {summary['runs']} runs"
    path = out_dir / "campaign.html"
    io.write_text_atomic(path, page.document(title))
    return path
