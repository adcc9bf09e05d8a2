"""Detector and descriptor evaluation against exact correspondences.

Metrics of one image pair, given keypoints ``kp1`` (N1, 2), ``kp2`` (N2, 2) px and a
correspondence model (:class:`HomographyWarp` for synthetic warps, :class:`DepthWarp`
for rendered frames with depth and poses)::

    shared     keypoints whose true correspondence lies inside the other image and is
               visible there (not occluded); only these count
    repeatability (symmetric, as in SuperPoint, DeTone et al. 2018)
               = (n1_rep + n2_rep) / (N1_shared + N2_shared), where a keypoint is
               repeated if a keypoint of the other image lies within ``eps_px`` (3 px) of
               its true correspondence (nearest neighbour, both directions)
    localization error
               mean distance of those nearest neighbours over the repeated keypoints of
               both directions, px
    matching score
               correct mutual-nearest-neighbour descriptor matches (error <= eps_px) divided
               by the mean number of shared keypoints, (N1_shared + N2_shared) / 2
    MMA@t      mean matching accuracy: share of the mutual-NN matches whose error is <= t px
               (t = 1, 3, 5; Dusmanu et al. 2019)
    mAP        mean average precision of descriptor matching (HPatches, Balntas et al. 2017;
               SuperPoint's "NN mAP"): every shared keypoint is matched to its nearest
               neighbour in descriptor space among the other image's shared keypoints; a
               match is correct when it lies within ``eps_px`` of the true correspondence;
               matches ranked by descriptor distance give a precision-recall curve whose
               recall is relative to the keypoints that HAVE a correct partner (repeated
               ones), AP = sum_k (R_k - R_k-1) P_k over the distinct distance thresholds
               (ties counted together, as scikit-learn's average_precision_score); the pair's
               value is the mean of both directions
    kp1, kp2   keypoints each detector returned (before the shared filter): with a budget
               ``n_max`` the comparison is fair only where they reach it

Over a dataset, each metric is averaged over the pairs (pairs without shared keypoints
are skipped for that metric).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from oins.render.camera import PinholeCamera, sample_bilinear
from oins.render.pose import world_to_pixel
from oins.vision.matching import match

MMA_THRESHOLDS_PX = (1.0, 3.0, 5.0)


@dataclass
class HomographyWarp:
    """Correspondences of a homography ``H`` (image 1 px -> image 2 px) between images of sizes (W, H)."""

    H: np.ndarray
    size1_wh: tuple[int, int]
    size2_wh: tuple[int, int]

    @staticmethod
    def _apply(H, uv):
        q = np.column_stack([uv, np.ones(len(uv))]) @ H.T
        return q[:, :2] / q[:, 2:]

    @staticmethod
    def _inside(uv, size_wh):
        w, h = size_wh
        return (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)

    def forward(self, uv1: np.ndarray):
        uv2 = self._apply(np.asarray(self.H, float), np.asarray(uv1, float).reshape(-1, 2))
        return uv2, self._inside(uv2, self.size2_wh)

    def backward(self, uv2: np.ndarray):
        uv1 = self._apply(np.linalg.inv(np.asarray(self.H, float)), np.asarray(uv2, float).reshape(-1, 2))
        return uv1, self._inside(uv1, self.size1_wh)


@dataclass
class DepthWarp:
    """Correspondences between two rendered frames from their depth maps and poses.

    ``depth`` maps are (H, W) float m along the optical axis (z_c); poses are
    ``cam_pos_w`` (3,) m and ``C_wc`` (3, 3) in one world frame (e.g. ECEF); ``camera`` is
    the :class:`oins.render.camera.PinholeCamera` that rendered both frames (pixels are
    unprojected and projected through its lens distortion), or a bare (3, 3) ``K`` for an
    ideal pinhole. A point is visible in the other frame when it projects inside it and
    the other frame's depth there agrees within ``rel_tol`` (relative) -- otherwise it is
    occluded.
    """

    depth1: np.ndarray
    pose1: tuple[np.ndarray, np.ndarray]
    depth2: np.ndarray
    pose2: tuple[np.ndarray, np.ndarray]
    camera: PinholeCamera | np.ndarray
    rel_tol: float = 0.01

    def __post_init__(self):
        if not isinstance(self.camera, PinholeCamera):
            h, w = np.shape(self.depth1)
            self.camera = PinholeCamera(w, h, np.asarray(self.camera, float))

    def _map(self, uv, d_src, pose_src, d_dst, pose_dst):
        uv = np.asarray(uv, float).reshape(-1, 2)
        z = sample_bilinear(d_src, uv)
        x_c = self.camera.pixel_rays(uv) * z[:, None]  # rays scaled to z = 1
        p_src, C_src = pose_src
        X = np.asarray(p_src, float) + x_c @ np.asarray(C_src, float).T
        p_dst, C_dst = pose_dst
        uv2, z2 = world_to_pixel(X, np.asarray(p_dst, float), np.asarray(C_dst, float), self.camera)
        zz = sample_bilinear(d_dst, uv2)
        valid = np.isfinite(z) & (z > 0) & np.isfinite(zz) & (z2 > 0)
        valid &= np.abs(zz - np.where(np.isfinite(z2), z2, np.inf)) <= self.rel_tol * np.abs(z2)
        return uv2, valid

    def forward(self, uv1):
        return self._map(uv1, self.depth1, self.pose1, self.depth2, self.pose2)

    def backward(self, uv2):
        return self._map(uv2, self.depth2, self.pose2, self.depth1, self.pose1)


def average_precision(distance: np.ndarray, correct: np.ndarray, n_positive: int) -> float:
    """Average precision of matches ranked by ascending ``distance`` (N,), labels ``correct`` (N,) bool.

    ``AP = sum_k (R_k - R_{k-1}) P_k`` over the distinct distance values (a group of equal
    distances enters at once), ``R = TP / n_positive``, ``P = TP / (TP + FP)``; NaN when
    ``n_positive`` is 0. Equals scikit-learn's ``average_precision_score(correct, -distance)``
    when ``n_positive`` = number of correct matches.
    """
    if n_positive <= 0:
        return float("nan")
    d = np.asarray(distance, float)
    c = np.asarray(correct, bool)
    if len(d) == 0:
        return 0.0
    order = np.argsort(d, kind="stable")
    d, c = d[order], c[order]
    last = np.r_[d[1:] != d[:-1], True]  # end of each group of equal distances
    tp = np.cumsum(c)[last].astype(float)
    fp = np.cumsum(~c)[last].astype(float)
    precision = tp / (tp + fp)
    recall = tp / float(n_positive)
    return float(np.sum(np.diff(np.r_[0.0, recall]) * precision))


def _nn_matches(d1: np.ndarray, d2: np.ndarray):
    """Nearest neighbour in ``d2`` of each row of ``d1``: (j (N1,), distance (N1,)); Hamming for uint8, else L2."""
    if len(d1) == 0 or len(d2) == 0:
        return np.full(len(d1), -1, np.int64), np.full(len(d1), np.inf)
    norm = cv2.NORM_HAMMING if d1.dtype == np.uint8 else cv2.NORM_L2
    a = d1 if d1.dtype == np.uint8 else d1.astype(np.float32)
    b = d2 if d2.dtype == np.uint8 else d2.astype(np.float32)
    m = cv2.BFMatcher(norm).match(np.ascontiguousarray(a), np.ascontiguousarray(b))
    j = np.full(len(d1), -1, np.int64)
    dist = np.full(len(d1), np.inf)
    for x in m:
        j[x.queryIdx] = x.trainIdx
        dist[x.queryIdx] = x.distance
    return j, dist


def _direction_ap(desc_a, desc_b, true_ab, kp_b, repeated_a, eps_px):
    """AP of the NN matches of shared keypoints a -> b (arrays already restricted to shared keypoints)."""
    j, dist = _nn_matches(desc_a, desc_b)
    ok = j >= 0
    err = np.full(len(j), np.inf)
    err[ok] = np.linalg.norm(true_ab[ok] - kp_b[j[ok]], axis=1)
    return average_precision(dist[ok], err[ok] <= eps_px, int(np.sum(repeated_a)))


def _nn(src_true: np.ndarray, dst: np.ndarray):
    if len(dst) == 0 or len(src_true) == 0:
        return np.full(len(src_true), np.inf), np.full(len(src_true), -1)
    d, i = cKDTree(dst).query(src_true)
    return d, i


def evaluate_pair(kp1: np.ndarray, kp2: np.ndarray, warp, desc1: np.ndarray | None = None,
                  desc2: np.ndarray | None = None, eps_px: float = 3.0,
                  mma_thresholds_px=MMA_THRESHOLDS_PX) -> dict:
    """Metrics of one pair (see module docstring); descriptors optional (then no matching metrics).

    Returns a dict with ``n1``, ``n2`` (shared counts), ``repeatability``,
    ``localization_error_px``, and with descriptors ``n_matches``, ``matching_score``,
    ``mma`` ({threshold: share}). Undefined ratios are NaN.
    """
    kp1 = np.asarray(kp1, float).reshape(-1, 2)
    kp2 = np.asarray(kp2, float).reshape(-1, 2)
    w12, v1 = warp.forward(kp1)
    w21, v2 = warp.backward(kp2)
    s1 = np.nonzero(v1)[0]
    s2 = np.nonzero(v2)[0]
    d12, _ = _nn(w12[s1], kp2[s2])
    d21, _ = _nn(w21[s2], kp1[s1])
    rep1 = d12 <= eps_px
    rep2 = d21 <= eps_px
    n_shared = len(s1) + len(s2)
    out = {
        "kp1": int(len(kp1)), "kp2": int(len(kp2)),
        "n1": int(len(s1)), "n2": int(len(s2)),
        "repeatability": float((rep1.sum() + rep2.sum()) / n_shared) if n_shared else float("nan"),
        "localization_error_px": float(np.concatenate([d12[rep1], d21[rep2]]).mean())
        if (rep1.sum() + rep2.sum()) else float("nan"),
    }
    if desc1 is not None and desc2 is not None:
        desc1 = np.asarray(desc1)
        desc2 = np.asarray(desc2)
        m = match(desc1[s1], desc2[s2], ratio=1.0, mutual=True) if len(s1) and len(s2) else None
        if m is None or len(m) == 0:
            err = np.zeros(0)
        else:
            err = np.linalg.norm(w12[s1][m.i1] - kp2[s2][m.i2], axis=1)
        out["n_matches"] = int(len(err))
        out["matching_score"] = float((err <= eps_px).sum() / (0.5 * n_shared)) if n_shared else float("nan")
        out["mma"] = {f"{t:g}": (float((err <= t).mean()) if len(err) else float("nan")) for t in mma_thresholds_px}
        ap = [_direction_ap(desc1[s1], desc2[s2], w12[s1], kp2[s2], rep1, eps_px) if len(s1) else float("nan"),
              _direction_ap(desc2[s2], desc1[s1], w21[s2], kp1[s1], rep2, eps_px) if len(s2) else float("nan")]
        ap = [a for a in ap if np.isfinite(a)]
        out["map"] = float(np.mean(ap)) if ap else float("nan")
    return out


def aggregate(results: list[dict]) -> dict:
    """Mean of each metric over pairs (NaN-skipping); ``pairs`` = number of pairs."""
    out: dict = {"pairs": len(results)}
    if not results:
        return out
    for key in ("repeatability", "localization_error_px", "matching_score", "map", "kp1", "kp2", "n1", "n2",
                "n_matches"):
        vals = np.array([r[key] for r in results if key in r], float)
        if len(vals):
            vals = vals[np.isfinite(vals)]
            out[key] = float(vals.mean()) if len(vals) else float("nan")
    if any("mma" in r for r in results):
        out["mma"] = {}
        for t in results[0].get("mma", {}):
            vals = np.array([r["mma"][t] for r in results if "mma" in r], float)
            vals = vals[np.isfinite(vals)]
            out["mma"][t] = float(vals.mean()) if len(vals) else float("nan")
    return out


def evaluate_dataset(dataset, names: list[str], budgets=(300, 1000), eps_px: float = 3.0,
                     progress=None, n_max: int | None = None) -> dict:
    """Evaluate detectors over every pair of a :class:`oins.vision.dataset.Dataset` at equal keypoint budgets.

    Each detector gives at most ``k`` keypoints per image for each budget ``k`` of ``budgets``
    (top-k by its response, its threshold relaxed until it reaches ``k`` where the image
    allows, :mod:`oins.vision.detectors`); ``kp1``/``kp2`` in the results say how many it
    actually returned. Pairs are grouped by their ``split`` (``oins dataset --split``; a
    plain dataset is one ``"sequence"`` split) and, inside a split, by ``variant``.
    Correspondences come from the dataset's depth maps and poses (:class:`DepthWarp`);
    ``correspondence_check_px`` reports how well those agree with the mesh ray-cast
    correspondences stored for each pair (median distance, visible grid points).
    ``n_max`` (older callers) is the same as ``budgets=(n_max,)``.

    Returns ``{"splits": {split: {"k": {"detectors": {name: aggregate}, "ranking": [names by
    repeatability], "variants": {variant: {name: aggregate}}}}}, "detectors"/"ranking": those
    of all pairs at the first budget, "budgets", "skipped": {name: reason},
    "correspondence_check_px", "pairs"}``.
    """
    from oins.vision import detectors as det

    if n_max is not None:
        budgets = (n_max,)
    budgets = tuple(int(k) for k in budgets)
    pairs = dataset.pairs
    skipped = {}
    usable = []
    for n in names:
        if det.available(n):
            usable.append(n)
        else:
            skipped[n] = "not in this OpenCV build"
    results: dict[tuple, list] = {}  # (budget, name) -> [(split, variant, metrics)]
    checks = []
    cache: dict[str, tuple] = {}
    total = max(len(pairs), 1)
    for k, pair in enumerate(pairs):
        warp = dataset.warp(pair)
        corr = dataset.correspondences(pair)
        vis = corr[:, 7] > 0
        if vis.any():
            uv2, ok = warp.forward(corr[vis, :2])
            d = np.linalg.norm(uv2[ok] - corr[vis][ok, 2:4], axis=1)
            if len(d):
                checks.append(np.median(d))
        group = (pair.get("split", "sequence"), pair.get("variant", ""))
        for budget in budgets:
            for name in usable:
                feats = []
                for fr in (pair["frame1"], pair["frame2"]):
                    key = f"{name}:{budget}:{fr}"
                    if key not in cache:
                        cache[key] = det.get(name)(dataset.image(fr), budget)
                    feats.append(cache[key])
                (uv1, d1), (uv2_, d2) = feats
                results.setdefault((budget, name), []).append(
                    (*group, evaluate_pair(uv1, uv2_, warp, d1, d2, eps_px=eps_px)))
        # a frame is used by a few neighbouring pairs (a reference by its variants): keep the cache small
        if len(cache) > 16 * max(len(usable), 1) * len(budgets):
            for key in list(cache)[: len(cache) // 2]:
                del cache[key]
        if progress:
            progress((k + 1) / total)

    def rank(agg):
        return sorted(agg, key=lambda n: -(agg[n].get("repeatability") or 0.0))

    split_names = list(dict.fromkeys(p.get("split", "sequence") for p in pairs))
    out_splits: dict = {}
    for sp in split_names:
        out_splits[sp] = {}
        for budget in budgets:
            agg = {n: aggregate([r for s_, _, r in results.get((budget, n), []) if s_ == sp]) for n in usable}
            variants = list(dict.fromkeys(v for s_, v, _ in results.get((budget, usable[0]), []) if s_ == sp)) \
                if usable else []
            out_splits[sp][str(budget)] = {
                "detectors": agg,
                "ranking": rank(agg),
                "variants": {v: {n: aggregate([r for s_, v_, r in results.get((budget, n), []) if s_ == sp and v_ == v])
                                 for n in usable} for v in variants},
            }
    first = {n: aggregate([r for _, _, r in results.get((budgets[0], n), [])]) for n in usable}
    return {
        "pairs": len(pairs),
        "eps_px": eps_px,
        "budgets": list(budgets),
        "max_keypoints": budgets[0],
        "correspondences": "depth maps + poses (DepthWarp)",
        "correspondence_check_px": float(np.median(checks)) if checks else None,
        "splits": out_splits,
        "detectors": first,
        "ranking": rank(first),
        "skipped": skipped,
    }
