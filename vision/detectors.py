"""A registry of keypoint detectors (with a descriptor each) for ``oins detectors``.

Every entry returns ``(uv (N, 2) px, desc (N, D))`` for a grey image: the ``n_max``
strongest described keypoints (top-k by the detector's own response, the SuperPoint
protocol of equal keypoint budgets), ``N <= n_max``:

=============  ============================================  ===========
name           detector                                      descriptor
=============  ============================================  ===========
harris         oins Harris (:mod:`oins.vision.harris`)       ORB (upright)
shi-tomasi     OpenCV goodFeaturesToTrack (min eigenvalue)   ORB (upright)
fast           OpenCV FAST-9, NMS                            ORB (upright)
orb            OpenCV ORB (oriented FAST + rBRIEF, pyramid)  ORB
sift           OpenCV SIFT                                   SIFT
akaze          OpenCV AKAZE                                  MLDB
=============  ============================================  ===========

Adaptive threshold: each detector first runs with its usual threshold; while it finds
fewer than ``n_max`` described keypoints, the threshold is relaxed step by step
(:data:`THRESHOLD_LEVELS`) down to a floor at the image's quantisation (e.g. Harris: the
response of a one-grey-level corner; FAST: 1 grey level), so every detector reaches the
budget where the image allows. Harris here is bucketing-free (top-k over the whole frame,
as the others); the front end's bucketing is a tracking choice, not a detector property.

AKAZE is in OpenCV 4's main modules but in OpenCV 5's contrib modules; where the
installed OpenCV lacks it, :func:`available` says so and ``oins detectors`` skips it with
a note.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from oins.errors import ValidationError
from oins.vision import harris
from oins.vision.descriptors import DescriptorParams, Describer

Detector = Callable[[np.ndarray, int], tuple[np.ndarray, np.ndarray]]

#: Thresholds tried in turn until the budget is reached (the first is each detector's usual one).
THRESHOLD_LEVELS: dict[str, tuple] = {
    # (threshold_rel, threshold_abs): 1e-11 is below a one-grey-level corner's 1.6e-11 peak
    "harris": ((1e-3, 1e-8), (1e-4, 1e-9), (1e-5, 1e-10), (0.0, 1e-11)),
    "shi-tomasi": (1e-3, 1e-4, 1e-5, 1e-6),  # qualityLevel (share of the best corner)
    "fast": (10, 5, 2, 1),  # grey levels
    "orb": (20, 10, 5, 2),  # FAST threshold of ORB, grey levels
    "sift": (0.04, 0.02, 0.01, 0.005, 0.0025),  # contrastThreshold
    "akaze": (1e-4, 3e-5, 1e-5, 3e-6),  # detector response threshold
}


def _empty(dim=32, dtype=np.uint8):
    return np.zeros((0, 2)), np.zeros((0, dim), dtype)


def _adaptive(name: str, run: Callable, n_max: int):
    """``run(level) -> (uv (N, 2), desc (N, D))`` strongest first, over :data:`THRESHOLD_LEVELS`
    until ``n_max`` keypoints come back; the ``n_max`` strongest of the last run."""
    uv, desc = _empty()
    for level in THRESHOLD_LEVELS[name]:
        uv, desc = run(level)
        if len(uv) >= n_max:
            break
    return uv[:n_max], desc[:n_max]


def _from_kps(kps, desc, dim=32, dtype=np.uint8):
    if desc is None or not kps:
        return _empty(dim, dtype)
    order = np.argsort([-k.response for k in kps], kind="stable")
    uv = np.array([kps[i].pt for i in order], float).reshape(-1, 2)
    return uv, desc[order]


_ORB = Describer(DescriptorParams("orb"))


def _orb_at(gray, uv):
    """Upright ORB descriptors at ``uv`` (strongest first); points too near the border dropped, order kept."""
    desc, keep = _ORB.compute(gray, uv)
    return uv[keep], desc


def _harris(gray, n_max):
    def run(level):
        rel, floor = level
        p = harris.HarrisParams(threshold_rel=rel, threshold_abs=floor, grid=(1, 1), max_per_cell=1 << 30,
                                max_corners=4 * n_max)
        return _orb_at(gray, harris.detect(gray, p).uv)

    return _adaptive("harris", run, n_max)


def _shi_tomasi(gray, n_max):
    def run(quality):
        pts = cv2.goodFeaturesToTrack(gray, maxCorners=4 * n_max, qualityLevel=quality, minDistance=4, blockSize=5)
        uv = np.zeros((0, 2)) if pts is None else pts.reshape(-1, 2).astype(float)
        return _orb_at(gray, uv)

    return _adaptive("shi-tomasi", run, n_max)


def _fast(gray, n_max):
    def run(threshold):
        kps = cv2.FastFeatureDetector_create(threshold=int(threshold), nonmaxSuppression=True).detect(gray)
        kps = sorted(kps, key=lambda k: -k.response)[: 4 * n_max]
        uv = np.array([k.pt for k in kps], float).reshape(-1, 2)
        return _orb_at(gray, uv)

    return _adaptive("fast", run, n_max)


def _orb(gray, n_max):
    def run(threshold):
        kps, desc = cv2.ORB_create(nfeatures=n_max, fastThreshold=int(threshold)).detectAndCompute(gray, None)
        return _from_kps(kps, desc)

    return _adaptive("orb", run, n_max)


def _sift(gray, n_max):
    def run(contrast):
        kps, desc = cv2.SIFT_create(nfeatures=n_max, contrastThreshold=contrast).detectAndCompute(gray, None)
        return _from_kps(kps, desc, 128, np.float32)

    return _adaptive("sift", run, n_max)


def _akaze_factory():
    """OpenCV's AKAZE constructor, or None: OpenCV 5 moved AKAZE to the contrib modules."""
    f = getattr(cv2, "AKAZE_create", None)
    if f is None and hasattr(cv2, "xfeatures2d"):
        f = getattr(cv2.xfeatures2d, "AKAZE_create", None)
    return f


def _akaze(gray, n_max):
    factory = _akaze_factory()
    if factory is None:
        raise ValidationError("--detectors", "detectors this OpenCV build has (AKAZE needs opencv-contrib "
                              f"with OpenCV {cv2.__version__})", "akaze")

    def run(threshold):
        kps, desc = factory(threshold=threshold).detectAndCompute(gray, None)
        return _from_kps(kps, desc, 61)

    return _adaptive("akaze", run, n_max)


DETECTORS: dict[str, Detector] = {
    "harris": _harris,
    "shi-tomasi": _shi_tomasi,
    "fast": _fast,
    "orb": _orb,
    "sift": _sift,
    "akaze": _akaze,
}


def available(name: str) -> bool:
    """Whether this OpenCV build provides the detector ``name``."""
    return name != "akaze" or _akaze_factory() is not None


def get(name: str) -> Detector:
    """The detector called ``name`` (see :data:`DETECTORS`)."""
    try:
        return DETECTORS[name]
    except KeyError:
        raise ValidationError("--detectors", f"names from {', '.join(DETECTORS)}", name) from None


def parse_list(text: str) -> list[str]:
    """``"harris,orb"`` -> ``["harris", "orb"]``, each checked."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise ValidationError("--detectors", "a comma-separated list of detector names", text)
    for n in names:
        get(n)
    return names
