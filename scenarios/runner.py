"""Pipeline runner behind ``oins fly``: truth, then each subsystem's stage, then metrics.

A stage is a function ``stage(ctx: RunContext) -> None`` that reads what earlier stages
left on the context, writes its files into ``ctx.out_dir`` (atomically, via
:mod:`oins.io`) and adds its figures to ``ctx.metrics``. Stages run in the order of
:data:`STAGES`; a stage whose scenario section is absent returns without doing anything.
"""

from __future__ import annotations

import math
import resource
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from oins import heap, io
from oins.errors import ValidationError
from oins.scenarios.schema import Scenario
from oins.render.stage import stage_render, stage_render_summary
from oins.scenarios.inertial import stage_inertial
from oins.scenarios.trajectory import TRUTH_COLUMNS, Trajectory, generate, output_stride
from oins.sensors.baro import stage_baro
from oins.sensors.gnss.stage import stage_gnss
from oins.scenarios.navigation import stage_navigation
from oins.sensors.radar_altimeter import stage_radar_altimeter
from oins.vision.stage import stage_vision
from oins.scenarios.outputs import stage_outputs

ProgressFactory = Callable[[str], Callable[[float], None]]


def _no_progress(_desc: str) -> Callable[[float], None]:
    return lambda _frac: None


@dataclass
class RunContext:
    """What a run knows: the scenario, the seed, the output folder, and results so far."""

    scenario: Scenario
    seed: int
    out_dir: Path
    duration_s: float | None = None
    truth_rate_hz: float = 10.0
    progress: ProgressFactory = _no_progress
    frame_cache: Any = None  #: oins.render.cache.FrameCache of rendered frames, or None
    truth: Trajectory | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    products: dict[str, Any] = field(default_factory=dict)

    def rng(self, stream: str) -> np.random.Generator:
        """An independent generator for one named stream (e.g. ``"imu"``), fixed by the seed.

        Streams do not share state, so adding a subsystem never changes another's noise.
        """
        return np.random.default_rng([self.seed, zlib.crc32(stream.encode())])


def stage_truth(ctx: RunContext) -> None:
    """Fly the route; write ``truth.csv`` at ``truth_rate_hz``.

    With an ``[imu]`` that integrates inside a step (``oversample`` > 1) the route is flown
    once at the finer step: ``ctx.products["truth_fine"]`` keeps it for the IMU and
    ``ctx.truth`` is its every ``oversample``-th sample (the scenario-step instants).
    """
    spec = ctx.scenario.route.spec()
    m = ctx.scenario.imu.oversample if ctx.scenario.imu is not None else 1
    recorded = ctx.products.get("recorded_trajectory")
    if recorded is not None:  # a flight-test track instead of the waypoints (oins fly --trajectory)
        fine = recorded.sample(spec, duration_s=ctx.duration_s, oversample=m)
        ctx.metrics["trajectory"] = recorded.describe()
    else:
        fine = generate(spec, duration_s=ctx.duration_s, progress=ctx.progress("trajectory"), oversample=m)
    ctx.products["truth_fine"] = fine
    # arrays of its own: the fine truth is released after the IMU is simulated (RELEASED_AFTER)
    ctx.truth = fine if m == 1 else fine.slice(None, None, m, copy=True)
    every = output_stride(ctx.truth_rate_hz, spec.time_step_s, "--truth-rate")
    io.write_csv(ctx.out_dir / "truth.csv", TRUTH_COLUMNS, ctx.truth.table(every))
    ctx.metrics["duration_s"] = float(ctx.truth.t_s[-1])
    ctx.metrics["distance_m"] = ctx.truth.distance_m()


#: The pipeline, in order: each stage reads what the earlier ones left on the context.
STAGES: list[tuple[str, Callable[[RunContext], None]]] = [
    ("truth", stage_truth),
    ("baro", stage_baro),  # before inertial: the baro-damped vertical channel uses it
    ("inertial", stage_inertial),
    ("gnss", stage_gnss),  # after inertial: writes the INS-minus-GNSS differences
    ("render", stage_render),
    ("radar_altimeter", stage_radar_altimeter),  # after render: shares its terrain tiles
    # the navigation loop: filter + camera front end + radar altimeter, in time order
    ("filter", stage_navigation),
    ("vision", stage_vision),  # open-loop front end, only when no filter ran the camera
    ("render_summary", stage_render_summary),  # last: the frame cache's hits and misses over the run
    ("outputs", stage_outputs),  # after all others: TUM, GeoJSON, KML, scenario.json from what they left
]


_RUNS_IN_PROCESS = [0]


def _count_run() -> int:
    """Runs this process has flown, this one included (``timing.process_runs``)."""
    _RUNS_IN_PROCESS[0] += 1
    return _RUNS_IN_PROCESS[0]


def fly(
    scenario: Scenario,
    out_dir: str | Path,
    seed: int | None = None,
    duration_s: float | None = None,
    progress: ProgressFactory | None = None,
    truth_rate_hz: float = 10.0,
    frame_cache=None,
    overrides: list[str] | None = None,
    trajectory=None,
    report: bool = True,
) -> dict[str, Any]:
    """Run the whole pipeline on ``scenario``; returns the metrics also written to ``metrics.json``.

    ``frame_cache``: a folder or :class:`oins.render.cache.FrameCache` for rendered frames (None:
    render every frame). ``overrides``: the ``--set`` texts the scenario was loaded with, recorded
    in ``metrics["overrides"]``. ``duration_s`` is capped by ``[route] duration_s``.

    Every input is checked first (:func:`oins.scenarios.preflight.check_scenario`, the output
    folder by :func:`oins.io.check_output`): bad input raises before anything is written.
    What the run writes is recorded as it is written in ``manifest.json``
    (:mod:`oins.scenarios.manifest`); a rerun into the folder removes only those files.

    ``trajectory``: a :class:`oins.scenarios.recorded.RecordedTrajectory` (a flight-test track)
    flown instead of the route's waypoints. ``report``: write ``report.html`` after ``metrics.json``.
    """
    from oins.scenarios.manifest import RunManifest, guarded_run, remove_previous_outputs
    from oins.scenarios.preflight import check_scenario

    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ValidationError("--duration", "a finite number of seconds > 0", duration_s)
    if not (math.isfinite(truth_rate_hz) and truth_rate_hz > 0):
        raise ValidationError("truth_rate_hz", "a finite number > 0", truth_rate_hz)
    output_stride(truth_rate_hz, scenario.route.time_step_s, "--truth-rate")  # fail before any work
    duration_s = scenario.route.run_duration_s(duration_s)
    est = check_scenario(scenario, "fly", duration_s)
    out = Path(out_dir)
    io.check_output(out, "--out", "folder", need_bytes=est.output_bytes)
    if frame_cache is not None:
        from oins.render.cache import FrameCache

        if not isinstance(frame_cache, FrameCache):
            frame_cache = FrameCache(frame_cache)  # an unwritable folder fails here, before any work
    ctx = RunContext(
        scenario=scenario,
        seed=scenario.seed if seed is None else seed,
        out_dir=out,
        duration_s=duration_s,
        truth_rate_hz=truth_rate_hz,
        progress=progress or _no_progress,
        frame_cache=frame_cache,
    )
    created = [d for d in [out, *out.parents] if not d.exists()]
    if trajectory is not None:
        ctx.products["recorded_trajectory"] = trajectory
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    # a rerun into the same folder first removes what the previous run wrote (its manifest), so
    # no stale file of another scenario stays beside the new ones; metrics.json marks a finished run
    remove_previous_outputs(ctx.out_dir)
    ctx.metrics.update({"scenario": scenario.name, "seed": ctx.seed})
    if overrides:
        ctx.metrics["overrides"] = list(overrides)
    manifest = RunManifest(ctx.out_dir, scenario.name, ctx.seed)
    with guarded_run(manifest, created):
        # BLAS on one thread for the whole run: threaded reductions made the last digit of
        # free_inertial.csv / estimate.tum differ between identical runs, and on a loaded
        # 2-core machine threaded BLAS spins (a 160 x 160 product 60x slower)
        from threadpoolctl import threadpool_limits

        with io.recording(manifest.add), threadpool_limits(limits=1, user_api="blas"):
            manifest.write()
            _run_stages(ctx, manifest, report)
    return ctx.metrics


#: Products no later stage of :func:`fly` reads, dropped after the stage named (the route's
#: truth at the IMU's fine step: about 170 MB over the whole two-hour seed route).
RELEASED_AFTER = {"inertial": ("truth_fine",)}


def _run_stages(ctx: RunContext, manifest, report: bool = True) -> None:
    t0 = time.perf_counter()
    stage_s = {}
    try:
        for name, stage in STAGES:
            ts = time.perf_counter()
            stage(ctx)
            stage_s[name] = time.perf_counter() - ts
            for key in RELEASED_AFTER.get(name, ()):
                ctx.products.pop(key, None)
            heap.release()  # the stage's freed temporaries leave the resident size (oins.heap)
    finally:
        # release the GL context now: left to the garbage collector, a finished run's context was
        # deleted at some allocation inside a later run's render call, leaving no context current
        # ("Attempt to retrieve context when no valid context", tests/vision/test_frontend.py)
        renderer = ctx.products.get("renderer")
        if renderer is not None:
            renderer.close()
    wall = time.perf_counter() - t0
    # every wall-clock figure lives under "timing" (stages may add theirs); the rest is reproducible
    ctx.metrics.setdefault("timing", {}).update({
        "wall_s": wall,
        "realtime_factor": ctx.metrics.get("duration_s", 0.0) / wall if wall > 0 else float("inf"),
        "stages_s": stage_s,
        # the process's peak resident memory so far: over the process_runs runs it flew (a
        # campaign's local workers fly one run each, a dask worker several)
        "peak_memory_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "process_runs": _count_run(),
    })
    ctx.metrics["files"] = sorted(set(manifest.names()) | {"metrics.json", "manifest.json"}
                                  | ({"report.html"} if report else set()))
    io.write_json(ctx.out_dir / "metrics.json", ctx.metrics)
    if report:  # reads the finished run folder (the same code as `oins report RUN_DIR`)
        from oins.scenarios.report import write_report

        write_report(ctx.out_dir)
