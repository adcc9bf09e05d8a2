"""The ``render`` stage of ``oins fly``: set up the scenario's renderer, write preview frames.

Runs only when the scenario has a ``[camera]`` section. Leaves for later stages:

``ctx.products["renderer"]``
    the :class:`oins.render.renderer.ScenarioRenderer` (terrain tiles cached inside it);
``ctx.products["frame_times_s"]``
    (M,) frame times at ``[camera] frame_rate_hz``.

Writes ``frames/frame_NNNNN.png`` (and ``frames/depth_NNNNN.npy``) for ``preview_frames``
frames spread evenly over the flight, and ``metrics["render"]`` (no wall times there: metrics
are bit-identical for the same scenario and seed).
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

    renderer = ScenarioRenderer(sc, seed=ctx.seed)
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
        "tiles_built": renderer.terrain.tiles_built,
    }
