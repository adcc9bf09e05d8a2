"""The map of reference points: ``landmarks.csv``, ``landmarks.geojson`` and its score.

The filter's landmarks (:class:`oins.fusion.landmark_map.LandmarkMap`, estimator side) are
written as a table and as RFC 7946 points, and scored against the truth here (evaluation
only, nothing is fed back):

- the truth of a landmark is the terrain point its track followed while the filter used it:
  the mean, over the track's frames from the landmark's first to its last observation, of
  its pixel ray cast from the TRUE camera pose into the rendering mesh (the
  ``true_x/y/z_e_m`` of ``features.parquet``, by :class:`oins.vision.frontend.FrontEndScorer`),
  or, in the exact test mode, the map node the pixel is the exact projection of. One frame's
  hit carries that frame's detection noise (0.15 px, about 1 m from 3.5 km, on the seed route:
  the hits of a track scatter by 1.0 m rms, median over tracks), which the filter's
  landmark, fitted to all of them, has not; the score against the first frame's hit alone
  (the definition before 2026-12-21) is kept as ``birth_frame_truth``;
- per landmark: the error (ENU at the landmark, m) and its NEES ``e^T P^-1 e`` (3 dof);
- ``metrics.json`` ``mapping``: ``count``, ``scored`` (with a truth), ``horizontal_error_95_m``,
  ``vertical_error_95_m``, ``horizontal_error_median_m``, ``nees`` (``mean``, ``dof`` 3,
  ``bounds_95``: the two-sided chi-square 95 % interval of a mean over the scored
  landmarks, ``chi2(3 N) / N``; landmarks seen from the same INS pose share its error, so
  the spread of the mean is wider than these bounds say: ``effective_samples`` and
  ``bounds_95_effective`` count the landmarks as ``N / tau``, ``tau`` the integrated
  autocorrelation time of their NEES in the order recorded), ``ends`` (lost / rejected /
  active at end), ``mean_observations``, and ``nees_final_joint``: the NEES of the
  landmarks still in use at the end, stacked, with their joint covariance (cross-covariances
  included: a proper chi-square(3 k) statistic of one run), ``value``, ``dof``, ``bounds_95``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from oins import io
from oins.exchange import Track, wgs84_lon_lat_h, write_geojson
from oins.fusion.landmark_map import END_NAMES, LANDMARK_COLUMNS, LANDMARK_FORMATS, LandmarkMap
from oins.fusion.scoring import mean_chi2_bounds


#: The ``features`` columns the landmarks' truth is read from.
TRUTH_COLUMNS = ("t_s", "track_id", "true_hit", "true_x_e_m", "true_y_e_m", "true_z_e_m")


def truth_from_features(lmap: LandmarkMap, chunks) -> tuple[np.ndarray, np.ndarray]:
    """ECEF truth (N, 3) of each landmark from the front end's feature rows: ``(track_mean,
    birth_frame)``, the mean of its track's ray-cast hits over the frames from the
    landmark's ``t_first_s`` to its ``t_last_s`` (both included), and the hit in the frame of
    ``t_first_s`` alone.

    ``chunks``: an iterable of ``(columns, rows)`` tables of ``features`` rows in any
    blocks (one per frame, or the row groups of ``features.parquet``: :func:`oins.io.iter_table`),
    with at least :data:`TRUTH_COLUMNS`. NaN where the track has no ray-cast hit in the
    window (resp. in the first frame). A track may carry several landmarks (one dropped, a
    later one started on it): each gets its own window.
    """
    n = len(lmap)
    tid = np.array([int(r.track_id) for r in lmap.records], np.int64)
    t0 = np.array([int(round(r.t_first_s * 1e6)) for r in lmap.records], np.int64)
    t1 = np.array([int(round(r.t_last_s * 1e6)) for r in lmap.records], np.int64)
    order = np.argsort(tid, kind="stable")
    tid_s = tid[order]
    mult = int(np.max(np.unique(tid_s, return_counts=True)[1])) if n else 0
    sums = np.zeros((n, 3))
    hits = np.zeros(n, np.int64)
    birth = np.full((n, 3), np.nan)
    for columns, f in chunks:
        if not len(f) or not n:
            continue
        c = {name: i for i, name in enumerate(columns)}
        f = f[f[:, c["true_hit"]] > 0]
        t_us = np.rint(f[:, c["t_s"]] * 1e6).astype(np.int64)
        row_tid = f[:, c["track_id"]].astype(np.int64)
        xyz = f[:, [c["true_x_e_m"], c["true_y_e_m"], c["true_z_e_m"]]]
        first = np.searchsorted(tid_s, row_tid)
        for p in range(mult):  # the p-th landmark of each row's track
            j = first + p
            inside = j < n
            j = np.where(inside, j, 0)
            k = order[j]
            inside &= (tid_s[j] == row_tid) & (t_us >= t0[k]) & (t_us <= t1[k])
            np.add.at(sums, k[inside], xyz[inside])
            np.add.at(hits, k[inside], 1)
            at_birth = inside & (t_us == t0[k])
            birth[k[at_birth]] = xyz[at_birth]
    mean = np.where(hits[:, None] > 0, sums / np.maximum(hits, 1)[:, None], np.nan)
    return mean, birth


def score_landmarks(lmap: LandmarkMap, truth_e_m) -> tuple[dict, np.ndarray, np.ndarray]:
    """Errors of the landmarks against ``truth_e_m`` (N, 3) ECEF (NaN rows: no truth).

    Returns ``(metrics["mapping"] dict, err_enu_m (N, 3), nees (N,))``.
    """
    n = len(lmap)
    X = lmap.positions_e_m()
    T = np.asarray(truth_e_m, float).reshape(-1, 3)
    err_e = X - T
    C = lmap.enu_rotations()
    err = np.einsum("kji,kj->ki", C, err_e) if n else np.zeros((0, 3))
    P = lmap.covariances_e_m2()
    nz = np.full(n, np.nan)
    ok = np.isfinite(err_e).all(axis=1) & np.isfinite(P).all(axis=(1, 2))
    for k in np.flatnonzero(ok):
        nz[k] = float(err_e[k] @ np.linalg.solve(P[k], err_e[k]))
    ends = {name: int(sum(r.end == e for r in lmap.records)) for e, name in END_NAMES.items()}
    m = int(np.sum(np.isfinite(err).all(axis=1)))
    out = {"count": n, "scored": m, "ends": ends,
           "mean_observations": float(np.mean([r.n_obs for r in lmap.records])) if n else 0.0}
    if m:
        good = np.isfinite(err).all(axis=1)
        h = np.hypot(err[good, 0], err[good, 1])
        v = np.abs(err[good, 2])
        out.update(horizontal_error_95_m=float(np.percentile(h, 95)), horizontal_error_median_m=float(np.median(h)),
                   vertical_error_95_m=float(np.percentile(v, 95)), vertical_error_median_m=float(np.median(v)))
    ids = np.asarray(lmap.final_ids, int)
    if ids.size and lmap.final_P_e_m2.shape == (3 * ids.size, 3 * ids.size) and np.isfinite(err_e[ids]).all():
        e = err_e[ids].reshape(-1)
        q = float(e @ np.linalg.solve(lmap.final_P_e_m2, e))
        dof = int(e.size)
        bounds = [float(b) for b in stats.chi2.ppf([0.025, 0.975], dof)]
        out["nees_final_joint"] = {"value": q, "dof": dof, "bounds_95": bounds}
    k = int(np.sum(np.isfinite(nz)))
    if k:
        # landmarks mapped at the same time share the pose's error: their sequence (in the order
        # they were recorded) is correlated, hence the effective bounds too
        out["nees"] = {"mean": float(np.mean(nz[np.isfinite(nz)])), "dof": 3, "landmarks": k, **mean_chi2_bounds(nz, 3)}
    return out, err, nz


def write_landmarks(out_dir, lmap: LandmarkMap, err_enu_m=None, nees=None, properties: dict | None = None) -> None:
    """``landmarks.csv`` (:data:`oins.fusion.landmark_map.LANDMARK_COLUMNS`, geodetic on the run's
    ellipsoid) and ``landmarks.geojson`` (RFC 7946 points on WGS-84 with the 1-sigma ellipse)."""
    table = lmap.table(err_enu_m, nees)
    io.write_csv(out_dir / "landmarks.csv", LANDMARK_COLUMNS, table, fmt=list(LANDMARK_FORMATS))
    c = {n: i for i, n in enumerate(LANDMARK_COLUMNS)}
    points = []
    if len(table):
        lat, lon, h = lmap.geodetic()
        llh = wgs84_lon_lat_h(Track("landmarks", table[:, c["t_first_s"]], lat, lon, h, lmap.ellipsoid))
        for row, (lo, la, hh) in zip(table, llh):
            def num(name, nd=4):
                v = float(row[c[name]])
                return round(v, nd) if math.isfinite(v) else None

            points.append({"lon_deg": float(lo), "lat_deg": float(la), "h_m": float(hh),
                           "name": f"landmark {int(row[c['id']])}", "kind": "landmark",
                           "id": int(row[c["id"]]), "track_id": int(row[c["track_id"]]),
                           "t_first_s": num("t_first_s", 3), "t_last_s": num("t_last_s", 3),
                           "n_obs": int(row[c["n_obs"]]), "end": END_NAMES[int(row[c["end"]])],
                           "sigma_major_m": num("sigma_major_m"), "sigma_minor_m": num("sigma_minor_m"),
                           "major_azimuth_deg": num("major_azimuth_deg", 2), "sigma_up_m": num("sigma_up_m")})
    write_geojson(out_dir / "landmarks.geojson", [], points,
                  {**(properties or {}), "ellipse": "1-sigma horizontal: sigma_major_m, sigma_minor_m, major axis "
                   "azimuth major_azimuth_deg (clockwise from north); heights above the WGS-84 ellipsoid"})


__all__ = ["truth_from_features", "score_landmarks", "write_landmarks"]
