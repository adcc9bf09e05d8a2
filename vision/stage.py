"""The ``vision`` stage of ``oins fly``: render, track, write ``features.csv``, score.

Runs only when the scenario has a ``[camera]`` section (``[vision]`` tunes it). The search
windows are predicted from the free-inertial solution (``ctx.products["free_inertial"]``)
when the scenario has an ``[imu]``, else from the true poses. Leaves the
:class:`oins.vision.frontend.FrontEndResult` in ``ctx.products["vision"]`` for the filter:
its ``table`` has the rows of :data:`oins.vision.frontend.FEATURE_COLUMNS`
(``t_s, track_id, u_px, v_px, sigma_px`` are the measurements; the ``true_*`` and
``*_err_px`` columns are truth, for evaluation only).
"""

from __future__ import annotations

from oins import io
from oins.vision.frontend import FEATURE_COLUMNS, run_scenario_frontend

#: ``features.csv`` number formats, one per column of FEATURE_COLUMNS.
FEATURE_FORMATS = ("%.6f", "%d", "%d", "%.4f", "%.4f", "%.4g", "%d", "%.4f", "%.4f", "%.4f", "%d", "%.4f", "%.4f")


def write_features(path, result) -> None:
    """Write a front-end result's measurements as CSV (atomically)."""
    io.write_csv(path, FEATURE_COLUMNS, result.table, fmt=FEATURE_FORMATS)


def stage_vision(ctx) -> None:
    """Front end on rendered frames; ``features.csv`` and ``metrics["vision"]``."""
    sc = ctx.scenario
    if getattr(sc, "camera", None) is None or ctx.truth is None or "vision" in ctx.products:
        return
    renderer = ctx.products.get("renderer")
    # prediction windows from the INS (the free-inertial solution of the inertial stage) when there is one
    nav = ctx.products.get("free_inertial")
    res = run_scenario_frontend(sc, ctx.truth, renderer=renderer, seed=ctx.seed, progress=ctx.progress("vision"),
                                nav=nav)
    write_features(ctx.out_dir / "features.csv", res)
    figures = dict(res.metrics)
    # wall time is not a result: it goes with the run's timings, so metrics stay reproducible
    ctx.metrics.setdefault("timing", {})["vision_ms_per_frame"] = figures.pop("ms_per_frame")
    ctx.metrics["vision"] = figures
    ctx.products["vision"] = res
