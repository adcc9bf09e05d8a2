"""Pipeline stage ``outputs`` (last): files for other tools, from what the earlier stages left.

Writes into the run folder:

- ``estimate.tum``, ``truth.tum``: the navigation estimate (the filter's solution,
  ``ctx.products["filter"].solution``, else the free-inertial one at the truth-table rate)
  and the truth at the same times, in one local ENU frame (origin: the truth's first
  position; stated in the header) for ``evo_ape tum truth.tum estimate.tum``
  (:mod:`oins.exchange`). Without an estimate only ``truth.tum`` (truth-table rate).
- ``track.geojson`` (RFC 7946) and ``track.kml``: truth and estimate tracks, GNSS outages
  (stretches with no satellite tracked) as tracks, filter rejections and RAIM alarms as points.
- ``scenario.json``: the scenario as flown (what ``oins report`` and replays read back).

Adds ``metrics["outputs"]``: the estimate's source and the frame's origin.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from oins import io
from oins.exchange import EnuOrigin, Track, write_geojson, write_kml, write_tum
from oins.scenarios.runfiles import RunFolder

log = logging.getLogger(__name__)

#: Names of the rejection kinds of ``filter_rejections.csv`` (``kind`` column).
REJECTION_KINDS = {1: "pseudorange", 2: "pseudorange rate", 3: "baro", 4: "camera", 5: "radar altimeter"}
SYSTEMS = {0: "", 1: "GPS", 2: "GLONASS"}


def estimate_track(ctx) -> Track | None:
    """The run's navigation estimate as a :class:`~oins.exchange.Track`: the filter's solution
    when the filter ran, else the free-inertial solution at the truth-table rate, else None."""
    res = ctx.products.get("filter")
    sol = getattr(res, "solution", None)
    source = "filter"
    if not _is_solution(sol):
        sol = ctx.products.get("free_inertial")
        source = "free_inertial"
        if not _is_solution(sol):
            return None
        # every IMU edge: thin to the truth table's rate
        step = float(np.median(np.diff(sol.t_s))) if len(sol.t_s) > 1 else 1.0
        every = max(1, int(round(1.0 / (ctx.truth_rate_hz * step))))
        idx = np.arange(0, len(sol.t_s), every)
    else:
        idx = np.arange(len(sol.t_s))
    return Track("estimate", np.asarray(sol.t_s)[idx], np.asarray(sol.lat_rad)[idx], np.asarray(sol.lon_rad)[idx],
                 np.asarray(sol.h_m)[idx], ctx.truth.ellipsoid, np.asarray(sol.q_nb_wxyz)[idx],
                 {"source": source})


def _is_solution(sol) -> bool:
    return sol is not None and all(hasattr(sol, a) for a in ("t_s", "lat_rad", "lon_rad", "h_m", "q_nb_wxyz")) \
        and len(sol.t_s) > 0


#: Times of :func:`truth_track` whose attitude is interpolated at once: scipy's rotations are
#: built only over the truth samples that bracket them (the whole seed route's truth is 666 400
#: attitude matrices at its 100 Hz step; all of them at once cost a few hundred MB).
TRUTH_TRACK_BLOCK = 1 << 15


def _slerp_xyzw(truth, t: np.ndarray) -> np.ndarray:
    """(M, 4) x, y, z, w quaternions of the truth's attitude at sorted or unsorted times ``t``
    (M,) s inside the truth, interpolated spherically between the samples that bracket each."""
    from scipy.spatial.transform import Rotation, Slerp

    n = len(truth.t_s)
    lo = max(int(np.searchsorted(truth.t_s, t.min(), side="right")) - 1, 0)
    hi = min(int(np.searchsorted(truth.t_s, t.max(), side="left")) + 1, n)
    lo = min(lo, max(n - 2, 0))  # at least two samples for the Slerp
    hi = min(max(hi, lo + 2), n)
    return Slerp(truth.t_s[lo:hi], Rotation.from_matrix(truth.C_nb[lo:hi]))(t).as_quat()


def truth_track(truth, t_s: np.ndarray) -> Track:
    """The truth at times ``t_s`` (s): positions interpolated linearly (exact on the truth's own
    samples), attitude by spherical interpolation (:data:`TRUTH_TRACK_BLOCK` times at a time)."""
    from scipy.spatial.transform import Rotation

    t = np.clip(np.asarray(t_s, float), truth.t_s[0], truth.t_s[-1])
    lon_u = np.unwrap(truth.lon_rad)
    lon = (np.interp(t, truth.t_s, lon_u) + math.pi) % (2 * math.pi) - math.pi
    q_xyzw = np.empty((len(t), 4))
    for i in range(0, len(t), TRUTH_TRACK_BLOCK):
        q_xyzw[i:i + TRUTH_TRACK_BLOCK] = _slerp_xyzw(truth, t[i:i + TRUTH_TRACK_BLOCK])
    # exact where t is a truth sample (Slerp leaves those to rounding)
    k = np.rint(np.interp(t, truth.t_s, np.arange(len(truth.t_s)))).astype(int)
    on = np.abs(truth.t_s[k] - t) < 1e-9
    lat = np.where(on, truth.lat_rad[k], np.interp(t, truth.t_s, truth.lat_rad))
    lon = np.where(on, truth.lon_rad[k], lon)
    h = np.where(on, truth.h_m[k], np.interp(t, truth.t_s, truth.h_m))
    if on.any():
        q_xyzw[on] = Rotation.from_matrix(truth.C_nb[k[on]]).as_quat()
    q = np.column_stack([q_xyzw[:, 3], q_xyzw[:, :3]])
    return Track("truth", t, lat, lon, h, truth.ellipsoid, q)


def run_events(run: RunFolder, truth: Track) -> tuple[list[Track], list[dict]]:
    """GNSS outages as truth segments and point events (rejections, RAIM alarms) of a run."""
    from oins.exchange import wgs84_lon_lat_h

    tracks = []
    for a, b in run.gnss_outages():
        sel = (truth.t_s >= a) & (truth.t_s <= b)
        if sel.sum() >= 2:
            tracks.append(Track("gnss-outage", truth.t_s[sel], truth.lat_rad[sel], truth.lon_rad[sel], truth.h_m[sel],
                                truth.ellipsoid, properties={"kind": "gnss outage", "t_start_s": a, "t_end_s": b}))
    points = []
    llh = wgs84_lon_lat_h(truth)

    def at(t):
        return {"lon_deg": float(np.interp(t, truth.t_s, llh[:, 0])), "lat_deg": float(np.interp(t, truth.t_s, llh[:, 1])),
                "h_m": float(np.interp(t, truth.t_s, llh[:, 2]))}

    rej = run.rejections()
    if rej is not None and len(rej) and rej.has("t_s", "kind"):
        for i in range(len(rej)):
            kind = REJECTION_KINDS.get(int(rej["kind"][i]), f"kind {int(rej['kind'][i])}")
            sat = ""
            if rej.has("system", "prn") and rej["prn"][i] > 0:
                if int(rej["kind"][i]) == 4:  # camera rows: the prn column holds the track
                    sat = f" track {int(rej['prn'][i])}"
                else:
                    sat = f" {SYSTEMS.get(int(rej['system'][i]), '')} {int(rej['prn'][i])}".rstrip()
            points.append({"name": f"rejected {kind}{sat}", "kind": "filter rejection", "t_s": float(rej["t_s"][i]),
                           **at(rej["t_s"][i])})
    for t in run.raim_alarms():
        points.append({"name": "RAIM alarm", "kind": "raim alarm", "t_s": float(t), **at(t)})
    return tracks, points


def stage_outputs(ctx) -> None:
    if ctx.truth is None:
        return
    io.write_json(ctx.out_dir / "scenario.json", ctx.scenario.model_dump(mode="json"))
    est = estimate_track(ctx)
    if est is not None:
        truth = truth_track(ctx.truth, est.t_s)
    else:
        every = max(1, int(round(1.0 / (ctx.truth_rate_hz * float(ctx.truth.t_s[1] - ctx.truth.t_s[0])))))
        truth = truth_track(ctx.truth, ctx.truth.t_s[::every])
    o = EnuOrigin(float(ctx.truth.lat_rad[0]), float(ctx.truth.lon_rad[0]), float(ctx.truth.h_m[0]),
                  ctx.truth.ellipsoid)
    who = f"oins run of scenario '{ctx.scenario.name}', seed {ctx.seed}"
    write_tum(ctx.out_dir / "truth.tum", truth, o, [f"{who}: truth"])
    tracks = [truth]
    if est is not None:
        write_tum(ctx.out_dir / "estimate.tum", est, o, [f"{who}: estimate ({est.properties['source']})"])
        tracks.append(est)
    run = RunFolder(ctx.out_dir)
    outages, points = run_events(run, truth)
    write_geojson(ctx.out_dir / "track.geojson", tracks + outages, points,
                  {"scenario": ctx.scenario.name, "seed": ctx.seed})
    write_kml(ctx.out_dir / "track.kml", tracks + outages, points, name=f"oins {ctx.scenario.name} seed {ctx.seed}")
    ctx.metrics["outputs"] = {
        "estimate": est.properties["source"] if est is not None else None,
        "tum_origin": {"lat_deg": math.degrees(o.lat_rad), "lon_deg": math.degrees(o.lon_rad), "h_m": o.h_m,
                       "ellipsoid": o.ellipsoid.name},
        "poses": int(len(truth.t_s)),
    }
