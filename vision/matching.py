"""Descriptor matching: mutual nearest neighbour + ratio test, prediction windows, RANSAC.

:func:`match` pairs descriptors ``d1[i] <-> d2[j]`` where ``j`` is ``i``'s nearest
neighbour, the nearest is clearly better than the second (``best < ratio * second``) and,
with ``mutual``, ``i`` is also ``j``'s nearest. With ``pred_uv1`` and ``uv2`` (and a
``window_px``) only candidates within ``window_px`` of ``i``'s predicted position (from
the INS pose) are considered, which both speeds matching up and removes far outliers.
:func:`verify` keeps the matches consistent with one two-view model (homography or
fundamental matrix) by RANSAC (OpenCV, which is deterministic).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2

import numpy as np
from scipy.spatial import cKDTree

from oins.errors import ValidationError


@dataclass
class Matches:
    """Index pairs ``(i1[k], i2[k])`` with descriptor distance ``distance[k]``."""

    i1: np.ndarray
    i2: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return len(self.i1)

    def subset(self, mask: np.ndarray) -> "Matches":
        return Matches(self.i1[mask], self.i2[mask], self.distance[mask])


def _empty() -> Matches:
    return Matches(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))


def pair_distances(d1: np.ndarray, d2: np.ndarray, i1: np.ndarray, i2: np.ndarray) -> np.ndarray:
    """Descriptor distances of the pairs ``(d1[i1], d2[i2])``: Hamming for uint8, L2 for float."""
    if d1.dtype == np.uint8:
        a = d1[i1]
        b = d2[i2]
        if a.shape[1] % 8 == 0:
            a = np.ascontiguousarray(a).view(np.uint64)
            b = np.ascontiguousarray(b).view(np.uint64)
        return np.bitwise_count(a ^ b).sum(axis=1).astype(np.float64)
    diff = d1[i1].astype(np.float64) - d2[i2].astype(np.float64)
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def _best_two(keys: np.ndarray, other: np.ndarray, dist: np.ndarray, dist_levels: int | None = None):
    """Per key: index of the best row, its distance, and the second-best distance (inf if none).

    ``dist_levels``: the distances are integers in ``[0, dist_levels)`` (Hamming): the order by
    (key, distance, other) is then one sort of a single int64 code instead of a 3-key lexsort
    (the same order: the (key, other) pairs are distinct, so the codes are).
    """
    n_other = int(other.max()) + 1 if len(other) else 1
    if dist_levels is not None and len(keys) and (int(keys.max()) + 1) * dist_levels * n_other < 2**62:
        code = (keys * dist_levels + dist.astype(np.int64)) * n_other + other
        order = np.argsort(code)
    else:
        order = np.lexsort((other, dist, keys))
    k = keys[order]
    first = np.ones(len(k), bool)
    first[1:] = k[1:] != k[:-1]
    idx_first = np.nonzero(first)[0]
    second = np.full(len(idx_first), np.inf)
    has2 = (idx_first + 1 < len(k))
    nxt = np.minimum(idx_first + 1, len(k) - 1)
    has2 &= k[nxt] == k[idx_first]
    second[has2] = dist[order][nxt[has2]]
    return k[idx_first], order[idx_first], dist[order][idx_first], second


def _match_dense(d1, d2, ratio, mutual, max_distance) -> Matches:
    """All-pairs matching with OpenCV's brute-force matcher (same rules as :func:`match`)."""
    norm = cv2.NORM_HAMMING if d1.dtype == np.uint8 else cv2.NORM_L2
    a = d1 if d1.dtype == np.uint8 else d1.astype(np.float32)
    b = d2 if d2.dtype == np.uint8 else d2.astype(np.float32)
    bf = cv2.BFMatcher(norm)
    knn = bf.knnMatch(a, b, k=2)
    n = len(knn)
    j = np.full(n, -1, np.int64)
    best = np.full(n, np.inf)
    second = np.full(n, np.inf)
    for i, ms in enumerate(knn):
        if ms:
            j[i] = ms[0].trainIdx
            best[i] = ms[0].distance
            if len(ms) > 1:
                second[i] = ms[1].distance
    ok = j >= 0
    if ratio < 1.0:
        ok &= best < ratio * second
    if max_distance is not None:
        ok &= best <= max_distance
    if mutual:
        back = bf.match(b, a)
        best_i_of_j = np.full(len(b), -1, np.int64)
        for mm in back:
            best_i_of_j[mm.queryIdx] = mm.trainIdx
        ok &= best_i_of_j[np.maximum(j, 0)] == np.arange(n)
    idx = np.nonzero(ok)[0]
    return Matches(idx.astype(np.int64), j[idx], best[idx])


def match(d1: np.ndarray, d2: np.ndarray, ratio: float = 0.8, mutual: bool = True,
          max_distance: float | None = None, pred_uv1: np.ndarray | None = None,
          uv2: np.ndarray | None = None, window_px: float | None = None) -> Matches:
    """Match descriptor sets.

    Parameters
    ----------
    d1, d2 : (N, D), (M, D) descriptors (uint8 binary -> Hamming, float -> L2).
    ratio : Lowe ratio; a match needs ``best < ratio * second`` (1 disables).
    mutual : require ``i`` to be ``j``'s nearest neighbour too.
    max_distance : reject matches with a larger descriptor distance.
    pred_uv1 : (N, 2) px, predicted positions of the ``d1`` points in the second image.
    uv2 : (M, 2) px, positions of the ``d2`` points.
    window_px : search radius around ``pred_uv1`` (needs ``pred_uv1`` and ``uv2``).
    """
    if not (0.0 < ratio <= 1.0):
        raise ValidationError("ratio", "a value in (0, 1]", ratio)
    d1 = np.asarray(d1)
    d2 = np.asarray(d2)
    if len(d1) == 0 or len(d2) == 0:
        return _empty()
    if d1.shape[1] != d2.shape[1] or d1.dtype != d2.dtype:
        raise ValidationError("descriptors", "two sets of the same kind and length",
                              f"{d1.shape} {d1.dtype} vs {d2.shape} {d2.dtype}")
    if window_px is not None:
        if pred_uv1 is None or uv2 is None:
            raise ValidationError("window_px", "pred_uv1 and uv2 given with it", None)
        tree = cKDTree(np.asarray(uv2, float))
        lists = tree.query_ball_point(np.asarray(pred_uv1, float), r=float(window_px))
        lens = np.fromiter(map(len, lists), dtype=np.int64, count=len(lists))
        if lens.sum() == 0:
            return _empty()
        ii = np.repeat(np.arange(len(d1)), lens)
        jj = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(lens.sum()))
    else:
        return _match_dense(d1, d2, ratio, mutual, max_distance)
    dist = pair_distances(d1, d2, ii, jj)
    levels = 8 * d1.shape[1] + 1 if d1.dtype == np.uint8 else None  # Hamming: integers 0 .. 8 D
    rows, pos, best, second = _best_two(ii, jj, dist, levels)
    cand_j = jj[pos]
    ok = best < ratio * second if ratio < 1.0 else np.ones(len(rows), bool)
    if max_distance is not None:
        ok &= best <= max_distance
    if mutual:
        cols, cpos, _, _ = _best_two(jj, ii, dist, levels)
        best_i_of_j = np.full(len(d2), -1, np.int64)
        best_i_of_j[cols] = ii[cpos]
        ok &= best_i_of_j[cand_j] == rows
    return Matches(rows[ok].astype(np.int64), cand_j[ok].astype(np.int64), best[ok])


def verify(uv1: np.ndarray, uv2: np.ndarray, model: str = "homography", threshold_px: float = 1.5,
           confidence: float = 0.999, max_iters: int = 2000) -> np.ndarray:
    """Inlier mask (K,) bool of matched points ``uv1[k] <-> uv2[k]`` under a RANSAC two-view model.

    ``model``: ``"homography"`` (a nadir view of distant terrain; exact for a plane) or
    ``"fundamental"`` (any rigid scene). Fewer points than the model needs -> all rejected.
    """
    uv1 = np.asarray(uv1, np.float64).reshape(-1, 2)
    uv2 = np.asarray(uv2, np.float64).reshape(-1, 2)
    n = len(uv1)
    if model == "homography":
        if n < 4:
            return np.zeros(n, bool)
        H, mask = cv2.findHomography(uv1, uv2, cv2.RANSAC, threshold_px, maxIters=max_iters,
                                     confidence=confidence)
    elif model == "fundamental":
        if n < 8:
            return np.zeros(n, bool)
        H, mask = cv2.findFundamentalMat(uv1, uv2, cv2.FM_RANSAC, threshold_px, confidence, max_iters)
    else:
        raise ValidationError("model", "'homography' or 'fundamental'", model)
    if H is None or mask is None:
        return np.zeros(n, bool)
    return mask.ravel().astype(bool)
