"""Batched Harris responses and descriptors with torch / kornia, on CPU or GPU (extra ``oins[kornia]``).

The response is the same quantity as :func:`oins.vision.harris.harris_response` (Sobel
gradients scaled as OpenCV, unnormalised box window, reflect-101 borders, ``R = det M -
k trace^2 M``), computed for a batch of images at once; thresholding, NMS, bucketing and
sub-pixel refinement then run per image with :func:`oins.vision.harris.detect_from_response`,
so the keypoints agree with the OpenCV backend (tested: >= 95 % of the keypoints within
0.1 px). Descriptors: kornia's SIFT descriptor (128 floats, RootSIFT) on upright 32x32
patches at the corners, batched; match them with L2 (:func:`oins.vision.matching.match`).
They are not OpenCV's SIFT descriptors (other sampling, weighting and normalisation: a
median cosine of about 0.6 between the two at the same corners): never mix the two.

Install with ``pip install "oins[kornia]"`` (``torch==2.13.0`` is a CPU build on the
project's machines). On a 2-core CPU this backend is slower than OpenCV; it exists for
batches on a GPU.
"""

from __future__ import annotations

import numpy as np

from oins.errors import OinsError, ValidationError
from oins.vision import harris


def _torch():
    try:
        import kornia  # noqa: F401
        import torch
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise OinsError("the kornia backend needs torch and kornia: pip install 'oins[kornia]'") from exc
    return torch


def available() -> bool:
    """Whether torch and kornia can be imported."""
    try:
        _torch()
        return True
    except OinsError:
        return False


def _as_batch(images, device):
    torch = _torch()
    if isinstance(images, torch.Tensor):
        x = images
    else:
        arr = np.asarray(images)
        if arr.ndim == 2:
            arr = arr[None]
        if arr.ndim != 3:
            raise ValidationError("images", "(B, H, W) or (H, W) grey images", arr.shape)
        x = torch.from_numpy(np.ascontiguousarray(arr))
    scale = 255.0 if x.dtype == torch.uint8 else 1.0
    return x.to(device=device, dtype=torch.float32)[:, None], scale


def harris_response_batch(images, k: float = 0.04, block_size: int = 5, device: str = "cpu"):
    """Harris responses of a batch: images (B, H, W) uint8/float (numpy or torch) -> (B, H, W) float32 tensor.

    Sobel aperture 3 (the OpenCV default); equal to :func:`oins.vision.harris.harris_response`
    up to float32 rounding.
    """
    torch = _torch()
    import kornia
    import torch.nn.functional as F

    if not (harris.K_MIN <= k <= harris.K_MAX):
        raise ValidationError("k", f"a value in [{harris.K_MIN}, {harris.K_MAX}]", k)
    x, scale = _as_batch(images, device)
    s = 1.0 / (4.0 * block_size * scale)  # OpenCV: 1 / (2^(ksize-1) * block_size [* 255])
    sobel_x = torch.tensor([[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]], device=x.device) * s
    gx = kornia.filters.filter2d(x, sobel_x[None], border_type="reflect")  # correlation, as OpenCV
    gy = kornia.filters.filter2d(x, sobel_x.T.contiguous()[None], border_type="reflect")
    prods = torch.cat([gx * gx, gx * gy, gy * gy], dim=1)  # (B, 3, H, W)
    a = block_size // 2
    b = block_size - 1 - a  # OpenCV's anchor at block_size // 2
    padded = F.pad(prods, (a, b, a, b), mode="reflect")
    summed = F.avg_pool2d(padded, block_size, stride=1) * float(block_size * block_size)
    sxx, sxy, syy = summed[:, 0], summed[:, 1], summed[:, 2]
    tr = sxx + syy
    return sxx * syy - sxy * sxy - k * tr * tr


def detect_batch(images, params: harris.HarrisParams | None = None, device: str = "cpu") -> list[harris.Corners]:
    """Harris corners of each image of a batch (B, H, W): responses batched, selection per image."""
    p = params or harris.HarrisParams()
    if p.ksize != 3 or p.window != "box":
        raise ValidationError("harris params", "ksize = 3 and window = 'box' for the kornia backend",
                              (p.ksize, p.window))
    R = harris_response_batch(images, p.k, p.block_size, device).cpu().numpy()
    imgs = np.asarray(images) if not hasattr(images, "cpu") else images.cpu().numpy()
    if imgs.ndim == 2:
        imgs = imgs[None]
    return [harris.detect_from_response(R[i], imgs[i], p) for i in range(len(R))]


def sift_descriptors(image, uv: np.ndarray, patch_px: int = 32, device: str = "cpu"):
    """kornia SIFT descriptors (N, 128) float32 at pixels ``uv`` (N, 2) of a grey image, batched over points.

    Patches are sampled bilinearly, upright, ``patch_px`` wide; returns ``(desc, keep)``
    with ``keep`` the indices of the points whose patch lies inside the image.
    """
    torch = _torch()
    import kornia
    import torch.nn.functional as F

    img = np.asarray(image)
    h, w = img.shape[:2]
    uv = np.asarray(uv, float).reshape(-1, 2)
    r = patch_px / 2.0
    keep = np.nonzero((uv[:, 0] >= r) & (uv[:, 0] < w - r) & (uv[:, 1] >= r) & (uv[:, 1] < h - r))[0]
    if len(keep) == 0:
        return np.zeros((0, 128), np.float32), keep
    x, scale = _as_batch(img, device)
    x = x / scale
    offs = (torch.arange(patch_px, device=x.device, dtype=torch.float32) - (patch_px - 1) / 2.0)
    c = torch.from_numpy(uv[keep]).to(x.device, torch.float32)
    gu = c[:, 0, None, None] + offs[None, None, :]
    gv = c[:, 1, None, None] + offs[None, :, None]
    grid = torch.stack([gu.expand(-1, patch_px, -1), gv.expand(-1, -1, patch_px)], dim=-1)
    grid = torch.stack([2.0 * (grid[..., 0] + 0.5) / w - 1.0, 2.0 * (grid[..., 1] + 0.5) / h - 1.0], dim=-1)
    patches = F.grid_sample(x.expand(len(keep), -1, -1, -1), grid, mode="bilinear", align_corners=False)
    desc = kornia.feature.SIFTDescriptor(patch_px, rootsift=True).to(x.device)(patches)
    return desc.detach().cpu().numpy().astype(np.float32), keep
