"""The ``render`` stage of ``oins fly``: set up the scenario's renderer, write preview frames.

Runs only when the scenario has a ``[camera]`` section. Leaves for later stages:

``ctx.products["renderer"]``
    the :class:`oins.render.renderer.ScenarioRenderer` (terrain tiles cached inside it);
``ctx.products["frame_times_s"]``
    (M,) frame times at ``[camera] frame_rate_hz``.

The renderer uses the run's frame cache (``ctx.frame_cache``, :mod:`oins.render.cache`), so
every later ``renderer.render_time`` (the vision stage's frames) reads cached clean frames.
Writes ``frames/frame_NNNNN.png`` (and ``frames/depth_NNNNN.npy``) for ``preview_frames``
frames spread evenly over the flight, and ``metrics["render"]`` (no wall times or cache
counts there: metrics are bit-identical for the same scenario and seed) with the true and
the nominal camera (``camera_truth``, ``camera_nominal``: ``fx_px, fy_px, cx_px, cy_px,
boresight_deg, dist_coeffs, lever_arm_b_m``). :func:`stage_render_summary`, the last stage,
puts the cache's hits and misses and the tiles built into ``metrics["timing"]["frame_cache"]``.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from oins import io
from oins.render.cli import write_image

log = logging.getLogger(__name__)


def stage_render(ctx) -> None:
    sc = ctx.scenario
    if getattr(sc, "camera", None) is None or ctx.truth is None:
        return
    from oins.render.renderer import ScenarioRenderer

    renderer = ScenarioRenderer(sc, seed=ctx.seed, frame_cache=getattr(ctx, "frame_cache", None))
    times = renderer.frame_times(ctx.truth)
    ctx.products["renderer"] = renderer
    ctx.products["frame_times_s"] = times
    n = min(sc.camera.preview_frames, len(times))
    picks = np.unique(np.linspace(0, len(times) - 1, n).round().astype(int)) if n else np.array([], int)
    frames_dir = ctx.out_dir / "frames"
    t0 = time.perf_counter()
    progress = ctx.progress("render previews")
    for k, i in enumerate(picks):
        frame = renderer.render_time(ctx.truth, float(times[i]))
        write_image(frames_dir / f"frame_{i:05d}.png", frame.rgb)
        with io.atomic_path(frames_dir / f"depth_{i:05d}.npy") as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, frame.depth_m)
        progress((k + 1) / len(picks))
    log.info("rendered %d preview frames in %.1f s", len(picks), time.perf_counter() - t0)
    ctx.metrics["render"] = {
        "width_px": renderer.camera.width_px,
        "height_px": renderer.camera.height_px,
        "hfov_deg": float(np.degrees(renderer.camera.hfov_rad)),
        "frame_rate_hz": sc.camera.frame_rate_hz,
        "frames": int(len(times)),
        "preview_frames": [int(i) for i in picks],
        "texel_m": renderer.terrain.texel_m,
        "terrain_seed": renderer.terrain.seed,
        "camera_truth": renderer.camera.summary(),
        "camera_nominal": renderer.nominal_camera.summary(),
    }


def stage_render_summary(ctx) -> None:
    """Last stage of ``oins fly``: the frame cache's use over the whole run (hits, misses, corrupt
    files, frames written, its folder) and the terrain tiles built, in ``metrics["timing"]["frame_cache"]``
    (beside the wall times: they depend on what earlier runs left in the cache, not on the scenario)."""
    renderer = ctx.products.get("renderer")
    if renderer is None:
        return
    stats = renderer.cache_stats() or {"dir": None}
    stats["tiles_built"] = renderer.terrain.tiles_built
    ctx.metrics.setdefault("timing", {})["frame_cache"] = stats
    if renderer.frame_cache is not None:
        log.info("frame cache %s: %d hits, %d misses (%d corrupt), %d written", stats["dir"], stats["hits"],
                 stats["misses"], stats["rejected"], stats["written"])
