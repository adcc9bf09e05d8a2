"""The ``vision`` stage of ``oins fly``: render, track, write ``features.parquet``, score.

Runs only when the scenario has a ``[camera]`` section (``[vision]`` tunes it). The search
windows are predicted from the free-inertial solution (``ctx.products["free_inertial"]``)
when the scenario has an ``[imu]``, else from the true poses. Leaves the
:class:`oins.vision.frontend.FrontEndResult` in ``ctx.products["vision"]`` for the filter:
its ``table`` has the rows of :data:`oins.vision.frontend.FEATURE_COLUMNS`
(``t_s, track_id, u_px, v_px, sigma_px`` are the measurements; the ``true_*`` and
``*_err_px`` columns are truth, for evaluation only).
"""

from __future__ import annotations

from pathlib import Path

from oins import io
from oins.vision.frontend import FEATURE_COLUMNS, run_scenario_frontend

#: ``features`` number formats (CSV; ``%d`` columns are int64 in Parquet), one per column of FEATURE_COLUMNS.
FEATURE_FORMATS = ("%.6f", "%d", "%d", "%.4f", "%.4f", "%.4g", "%d", "%.4f", "%.4f", "%.4f", "%d", "%.4f", "%.4f")
#: Evaluation-only columns rounded in the Parquet log (the measurements keep every bit): the
#: pixel errors to 1e-3 px (medians are 0.15 px), the ray-cast truth points to 1 mm (the ray
#: caster's float32 is good to about 2 mm, terrain/raycast.py). The whole seed-male route's
#: features.parquet: 228.6 MB with every bit, 201.1 MB so (the run folder 324 -> 297 MB).
FEATURE_DECIMALS = {"match_err_px": 3, "track_err_px": 3, "true_x_e_m": 3, "true_y_e_m": 3, "true_z_e_m": 3}


#: ``features`` columns stored as int64 in Parquet (frame, track id, observation count, ray-cast hit).
FEATURE_INT_COLUMNS = tuple(c for c, f in zip(FEATURE_COLUMNS, FEATURE_FORMATS) if f == "%d")


def feature_writer(path_stem, formats=None) -> io.TableWriter:
    """A :class:`oins.io.TableWriter` of the ``features`` log that takes the front end's rows
    frame by frame (:class:`oins.vision.frontend.FrontEndScorer`'s ``sink``): the same file as
    :func:`write_features` of the whole table, without holding it."""
    return io.TableWriter(path_stem, FEATURE_COLUMNS, formats=formats, fmt=FEATURE_FORMATS,
                          decimals=FEATURE_DECIMALS, int_columns=FEATURE_INT_COLUMNS)


def write_features(path, result, formats=None) -> None:
    """Write a front-end result's measurements (atomically) as the ``features`` log
    (:func:`oins.io.write_table`: ``path`` without suffix, ``.parquet`` by default; a
    ``.csv`` / ``.parquet`` suffix picks that format)."""
    path = Path(path)
    if path.suffix in (".csv", ".parquet"):
        formats, path = (path.suffix[1:],), path.with_suffix("")
    io.write_table(path, FEATURE_COLUMNS, result.table, formats=formats, fmt=FEATURE_FORMATS,
                   decimals=FEATURE_DECIMALS)


def stage_vision(ctx) -> None:
    """Front end on rendered frames; ``features.parquet`` and ``metrics["vision"]``."""
    sc = ctx.scenario
    if getattr(sc, "camera", None) is None or ctx.truth is None or "vision" in ctx.products:
        return
    renderer = ctx.products.get("renderer")
    # prediction windows from the INS (the free-inertial solution of the inertial stage) when there is one
    nav = ctx.products.get("free_inertial")
    res = run_scenario_frontend(sc, ctx.truth, renderer=renderer, seed=ctx.seed, progress=ctx.progress("vision"),
                                nav=nav)
    write_features(ctx.out_dir / "features", res)
    figures = dict(res.metrics)
    # wall time is not a result: it goes with the run's timings, so metrics stay reproducible
    ctx.metrics.setdefault("timing", {})["vision_ms_per_frame"] = figures.pop("ms_per_frame")
    ctx.metrics["vision"] = figures
    ctx.products["vision"] = res
