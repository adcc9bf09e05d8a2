"""Harris corner detector (seed section 4.2): response, threshold, NMS, sub-pixel, buckets.

The structure tensor of a grey image ``I`` summed over a window ``W``::

    M = sum_W [[Ix^2, Ix Iy], [Ix Iy, Iy^2]]
    R = det(M) - k trace(M)^2,        k in [0.04, 0.15]

Gradients are Sobel derivatives (aperture ``ksize``) scaled exactly as OpenCV's
``cornerHarris`` does (``1 / (2^(ksize-1) * block_size * 255)`` for 8-bit images), and
the window is an unnormalised ``block_size`` box (or a Gaussian of that size), so the box
response equals ``cv2.cornerHarris`` (tested). A corner is a local maximum of ``R`` over a
``(2 nms_radius + 1)^2`` neighbourhood above the threshold; its position is refined to
sub-pixel precision; spatial bucketing keeps the strongest corners of each cell of a grid
so that points cover the whole frame.

Pixel coordinates follow OpenCV: ``(u, v)`` = (column, row), the centre of the top-left
pixel is ``(0, 0)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from oins.errors import ValidationError

K_MIN = 0.04
K_MAX = 0.15


@dataclass(frozen=True)
class HarrisParams:
    """Parameters of :func:`detect`.

    Attributes
    ----------
    k : Harris constant, in [0.04, 0.15].
    block_size : side of the summation window, px (odd, >= 3).
    ksize : Sobel aperture (1, 3, 5 or 7).
    window : ``"box"`` (as OpenCV) or ``"gaussian"`` (sigma = block_size / 4).
    threshold_rel : keep corners with ``R > threshold_rel * max(R)``.
    threshold_abs : absolute floor on ``R`` (response of 8-bit images, see :func:`structure_tensor`):
        the default 1e-8 is the peak response of a 5-grey-level step corner (a 1-level corner
        gives 1.6e-11, a 16-level one 1.1e-6), so quantisation ripples on water give no corners.
    nms_radius_px : non-maximum suppression radius, px.
    subpixel : ``"quadratic"`` (fit of R on 3x3), ``"cornersubpix"`` (OpenCV's gradient
        method) or ``"none"``.
    border_px : corners closer than this to the image edge are dropped (descriptors need room).
    grid : (columns, rows) of the bucketing grid; (1, 1) disables bucketing.
    max_per_cell : strongest corners kept per cell.
    max_corners : overall cap (strongest first), 0 = no cap.
    """

    k: float = 0.04
    block_size: int = 5
    ksize: int = 3
    window: str = "box"
    threshold_rel: float = 0.001
    threshold_abs: float = 1e-8
    nms_radius_px: int = 3
    subpixel: str = "quadratic"
    border_px: int = 16
    grid: tuple[int, int] = (8, 6)
    max_per_cell: int = 12
    max_corners: int = 0

    def __post_init__(self):
        if not (K_MIN <= self.k <= K_MAX):
            raise ValidationError("harris.k", f"a value in [{K_MIN}, {K_MAX}]", self.k)
        if self.block_size < 2:
            raise ValidationError("harris.block_size", ">= 2", self.block_size)
        if self.ksize not in (1, 3, 5, 7):
            raise ValidationError("harris.ksize", "1, 3, 5 or 7", self.ksize)
        if self.window not in ("box", "gaussian"):
            raise ValidationError("harris.window", "'box' or 'gaussian'", self.window)
        if not (0.0 <= self.threshold_rel < 1.0):
            raise ValidationError("harris.threshold_rel", "a value in [0, 1)", self.threshold_rel)
        if self.nms_radius_px < 1:
            raise ValidationError("harris.nms_radius_px", ">= 1", self.nms_radius_px)
        if self.subpixel not in ("quadratic", "cornersubpix", "none"):
            raise ValidationError("harris.subpixel", "'quadratic', 'cornersubpix' or 'none'", self.subpixel)
        if len(self.grid) != 2 or min(self.grid) < 1:
            raise ValidationError("harris.grid", "two positive integers (columns, rows)", self.grid)
        if self.max_per_cell < 1:
            raise ValidationError("harris.max_per_cell", ">= 1", self.max_per_cell)


@dataclass
class Corners:
    """Detected corners.

    Attributes
    ----------
    uv : (N, 2) float64 pixel coordinates (u = column, v = row), sub-pixel.
    response : (N,) Harris response at the integer peak.
    """

    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    response: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.uv)


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) uint8/float grey image from an (H, W) or (H, W, 3) RGB image."""
    image = np.asarray(image)
    if image.ndim == 3:
        if image.shape[2] != 3:
            raise ValidationError("image", "(H, W) or (H, W, 3)", image.shape)
        return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    if image.ndim != 2:
        raise ValidationError("image", "(H, W) or (H, W, 3)", image.shape)
    return image


def structure_tensor(gray: np.ndarray, block_size: int = 5, ksize: int = 3, window: str = "box"):
    """Windowed structure tensor entries ``(Sxx, Sxy, Syy)``, each (H, W) float32.

    Gradient scale and border handling (reflect-101) as in OpenCV's ``cornerHarris``.
    """
    gray = to_gray(gray)
    scale = float(1 << (ksize - 1)) * block_size if ksize > 0 else 2.0 * block_size
    if gray.dtype == np.uint8:
        scale *= 255.0
    scale = 1.0 / scale
    border = cv2.BORDER_REFLECT_101
    dx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=ksize, scale=scale, borderType=border)
    dy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=ksize, scale=scale, borderType=border)
    prods = (dx * dx, dx * dy, dy * dy)
    if window == "box":
        return tuple(cv2.boxFilter(p, cv2.CV_32F, (block_size, block_size), normalize=False, borderType=border)
                     for p in prods)
    size = block_size | 1
    sigma = block_size / 4.0
    # Gaussian weights normalised to the box's total weight, so thresholds compare.
    return tuple(cv2.GaussianBlur(p, (size, size), sigma, borderType=border) * float(block_size * block_size)
                 for p in prods)


def harris_response(gray: np.ndarray, k: float = 0.04, block_size: int = 5, ksize: int = 3,
                    window: str = "box") -> np.ndarray:
    """Harris response ``R = det M - k trace(M)^2``, (H, W) float32 (dimensionless for uint8 input)."""
    if not (K_MIN <= k <= K_MAX):
        raise ValidationError("k", f"a value in [{K_MIN}, {K_MAX}]", k)
    sxx, sxy, syy = structure_tensor(gray, block_size, ksize, window)
    tr = sxx + syy
    return sxx * syy - sxy * sxy - np.float32(k) * tr * tr


def shi_tomasi_response(gray: np.ndarray, block_size: int = 5, ksize: int = 3) -> np.ndarray:
    """Smaller eigenvalue of the structure tensor, (H, W) float32 (Shi-Tomasi / KLT score)."""
    sxx, sxy, syy = structure_tensor(gray, block_size, ksize, "box")
    half_tr = 0.5 * (sxx + syy)
    return half_tr - np.sqrt(np.maximum(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))


def nms_peaks(response: np.ndarray, radius_px: int, threshold: float, border_px: int = 0):
    """Integer local maxima of ``response`` above ``threshold``: (rows, cols) int arrays.

    A maximum is the largest value of its ``(2 radius_px + 1)^2`` window. Ties keep one
    peak: a connected plateau of equal maxima (e.g. the 3x3 plateau of a single dark
    pixel) is represented by its pixel nearest the plateau's centroid, and of equal
    maxima still within one window of each other the first in row-major order is kept.
    """
    size = 2 * radius_px + 1
    dil = cv2.dilate(response, cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)))
    peak = (response >= dil) & (response > threshold)
    b = max(int(border_px), 1)  # the quadratic fit needs a 1-px margin
    peak[:b, :] = False
    peak[-b:, :] = False
    peak[:, :b] = False
    peak[:, -b:] = False
    w = peak.shape[1]
    code = np.flatnonzero(peak)  # row-major, increasing (np.nonzero of the 2-D mask is 15x slower)
    rows, cols = np.divmod(code, w)
    if len(rows) < 2:
        return rows, cols
    # plateaus: 8-connected components of the peak mask (their pixels are equal maxima); none
    # unless two peak pixels touch (then every component is one pixel and nothing changes)
    touch = any(np.isin(code + off, code, assume_unique=True).any() for off in (1, w - 1, w, w + 1))
    if touch:
        n_lab, labels = cv2.connectedComponents(peak.astype(np.uint8), connectivity=8)
        lab = labels[rows, cols]
    if touch and n_lab - 1 < len(rows):
        cnt = np.bincount(lab, minlength=n_lab).astype(np.float64)
        cr = np.bincount(lab, weights=rows, minlength=n_lab) / np.maximum(cnt, 1)
        cc = np.bincount(lab, weights=cols, minlength=n_lab) / np.maximum(cnt, 1)
        d2 = (rows - cr[lab]) ** 2 + (cols - cc[lab]) ** 2
        order = np.lexsort((np.arange(len(rows)), d2, lab))  # per label: nearest the centroid, then row-major
        first = np.ones(len(order), bool)
        first[1:] = lab[order][1:] != lab[order][:-1]
        keep = np.sort(order[first])
        rows, cols = rows[keep], cols[keep]
    # separate equal maxima within one window of each other: keep the first (row-major); two
    # maxima within one window are equal (each is the other's window maximum), so there are
    # none when the peaks' responses are all distinct
    vals = np.sort(response[rows, cols])
    if not np.any(vals[1:] == vals[:-1]):
        return rows, cols
    from scipy.spatial import cKDTree

    pairs = cKDTree(np.column_stack([rows, cols])).query_pairs(radius_px, p=np.inf, output_type="ndarray")
    if len(pairs):
        drop = np.zeros(len(rows), bool)
        for i, j in sorted(map(tuple, np.sort(pairs, axis=1).tolist())):
            if not drop[i]:
                drop[j] = True
        rows, cols = rows[~drop], cols[~drop]
    return rows, cols


def refine_quadratic(response: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Sub-pixel peaks by a 2-D quadratic fit of ``response`` on each 3x3 neighbourhood.

    Returns (N, 2) float64 ``(u, v)``; offsets are clipped to +-0.5 px.
    """
    r, c = rows, cols
    # the 3x3 neighbourhoods only, in float64 (not the whole map: the same values)
    n = response[np.add.outer(r, (-1, 0, 1))[:, :, None], np.add.outer(c, (-1, 0, 1))[:, None, :]].astype(np.float64)
    f0 = n[:, 1, 1]
    fx = 0.5 * (n[:, 1, 2] - n[:, 1, 0])
    fy = 0.5 * (n[:, 2, 1] - n[:, 0, 1])
    fxx = n[:, 1, 2] - 2.0 * f0 + n[:, 1, 0]
    fyy = n[:, 2, 1] - 2.0 * f0 + n[:, 0, 1]
    fxy = 0.25 * (n[:, 2, 2] - n[:, 2, 0] - n[:, 0, 2] + n[:, 0, 0])
    det = fxx * fyy - fxy * fxy
    ok = det > 0  # a maximum has a negative-definite Hessian: det > 0 and fxx < 0
    safe = np.where(ok, det, 1.0)
    du = np.where(ok, -(fyy * fx - fxy * fy) / safe, 0.0)
    dv = np.where(ok, -(fxx * fy - fxy * fx) / safe, 0.0)
    du = np.clip(du, -0.5, 0.5)
    dv = np.clip(dv, -0.5, 0.5)
    return np.column_stack([c + du, r + dv])


def bucket_select(uv: np.ndarray, score: np.ndarray, shape_hw: tuple[int, int], grid: tuple[int, int],
                  max_per_cell: int, max_total: int = 0) -> np.ndarray:
    """Indices of the strongest ``max_per_cell`` points of each grid cell (then strongest first).

    ``grid`` is (columns, rows); ties broken by index so the result is deterministic.
    """
    if len(uv) == 0:
        return np.zeros(0, dtype=np.int64)
    h, w = shape_hw
    gx, gy = grid
    cx = np.clip((uv[:, 0] * gx / w).astype(np.int64), 0, gx - 1)
    cy = np.clip((uv[:, 1] * gy / h).astype(np.int64), 0, gy - 1)
    cell = cy * gx + cx
    order = np.lexsort((np.arange(len(uv)), -score, cell))
    cell_sorted = cell[order]
    start = np.searchsorted(cell_sorted, cell_sorted, side="left")
    rank = np.arange(len(order)) - start
    keep = order[rank < max_per_cell]
    keep = keep[np.lexsort((keep, -score[keep]))]
    if max_total and len(keep) > max_total:
        keep = keep[:max_total]
    return keep


def detect(image: np.ndarray, params: HarrisParams | None = None) -> Corners:
    """Harris corners of an image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 (or float) image.
    params : detector parameters (defaults of :class:`HarrisParams`).

    Returns
    -------
    Corners, strongest first.
    """
    p = params or HarrisParams()
    gray = to_gray(image)
    R = harris_response(gray, p.k, p.block_size, p.ksize, p.window)
    return detect_from_response(R, gray, p)


def detect_from_response(R: np.ndarray, gray: np.ndarray, params: HarrisParams | None = None) -> Corners:
    """Threshold, NMS, bucketing and sub-pixel refinement of a Harris response map.

    ``R`` (H, W) float32 as from :func:`harris_response` (or another backend computing the
    same response, e.g. :mod:`oins.vision.kornia_backend`); ``gray`` (H, W) is the image
    (used by the ``"cornersubpix"`` refinement).
    """
    p = params or HarrisParams()
    R = np.asarray(R, dtype=np.float32)
    rmax = float(R.max()) if R.size else 0.0
    thr = max(p.threshold_rel * rmax, p.threshold_abs, 0.0)
    rows, cols = nms_peaks(R, p.nms_radius_px, thr, p.border_px)
    if len(rows) == 0:
        return Corners()
    score = R[rows, cols].astype(np.float64)
    uv_int = np.column_stack([cols, rows]).astype(np.float64)
    keep = bucket_select(uv_int, score, gray.shape[:2], tuple(p.grid), p.max_per_cell, p.max_corners)
    rows, cols, score = rows[keep], cols[keep], score[keep]
    if p.subpixel == "quadratic":
        uv = refine_quadratic(R, rows, cols)
    elif p.subpixel == "cornersubpix":
        pts = np.column_stack([cols, rows]).astype(np.float32).reshape(-1, 1, 2)
        g = gray if gray.dtype == np.uint8 else gray.astype(np.float32)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.01)
        pts = cv2.cornerSubPix(g, pts, (2, 2), (-1, -1), crit)
        uv = pts.reshape(-1, 2).astype(np.float64)
        # a refinement that wandered off is not trusted
        moved = np.hypot(uv[:, 0] - cols, uv[:, 1] - rows) > 1.5
        uv[moved] = np.column_stack([cols, rows])[moved]
    else:
        uv = np.column_stack([cols, rows]).astype(np.float64)
    return Corners(uv=uv, response=score)
