"""A registry of keypoint detectors (with a descriptor each) for ``oins detectors``.

Every entry returns ``(uv (N, 2) px, desc (N, D))`` for a grey image with at most
``n_max`` keypoints, strongest first:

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


def _from_kps(kps, desc, n_max):
    if desc is None or not kps:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    order = np.argsort([-k.response for k in kps], kind="stable")[:n_max]
    uv = np.array([kps[i].pt for i in order], float)
    return uv, desc[order]


def _orb_at(gray, uv, n_max):
    uv = uv[:n_max]
    desc, keep = Describer(DescriptorParams("orb")).compute(gray, uv)
    return uv[keep], desc


def _harris(gray, n_max):
    c = harris.detect(gray, harris.HarrisParams(max_corners=n_max * 2))
    return _orb_at(gray, c.uv, n_max)


def _shi_tomasi(gray, n_max):
    pts = cv2.goodFeaturesToTrack(gray, maxCorners=n_max * 2, qualityLevel=0.001, minDistance=4, blockSize=5)
    uv = np.zeros((0, 2)) if pts is None else pts.reshape(-1, 2).astype(float)
    return _orb_at(gray, uv, n_max)


def _fast(gray, n_max):
    kps = cv2.FastFeatureDetector_create(threshold=10, nonmaxSuppression=True).detect(gray)
    kps = sorted(kps, key=lambda k: -k.response)[: n_max * 2]
    uv = np.array([k.pt for k in kps], float).reshape(-1, 2)
    return _orb_at(gray, uv, n_max)


def _orb(gray, n_max):
    kps, desc = cv2.ORB_create(nfeatures=n_max).detectAndCompute(gray, None)
    return _from_kps(kps, desc, n_max)


def _sift(gray, n_max):
    kps, desc = cv2.SIFT_create(nfeatures=n_max).detectAndCompute(gray, None)
    if desc is None:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    return _from_kps(kps, desc, n_max)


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
    kps, desc = factory(threshold=1e-4).detectAndCompute(gray, None)
    return _from_kps(kps, desc, n_max)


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
