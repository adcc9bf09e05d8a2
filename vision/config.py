"""The scenario's ``[vision]`` section (a pydantic model imported by ``oins.scenarios.schema``).

The front end runs when the scenario has a ``[camera]`` section; ``[vision]`` tunes it and
may be left out (defaults below). Keys (all optional)::

    [vision]
    frame_rate_hz = 2.0          # frames processed per second (default: the camera's frame_rate_hz)
    harris_k = 0.04              # Harris constant, 0.04 .. 0.15
    block_size = 5               # structure-tensor window, px
    threshold_rel = 0.001        # corners need R > threshold_rel * max R
    threshold_abs = 1e-8         # ... and R > threshold_abs (1e-8: a corner of 5 grey levels contrast)
    nms_radius_px = 3
    grid = [8, 6]                # bucketing grid (columns, rows)
    max_per_cell = 12            # corners kept per cell (8 x 6 x 12 = 576 at most)
    subpixel = "quadratic"       # or "cornersubpix", "none"
    descriptor = "orb"           # or "sift"
    ratio = 0.8                  # Lowe ratio test
    max_distance = 64.0          # descriptor distance limit (bits for ORB; None = off)
    window_px = 40.0             # search window around the predicted position (0 = whole frame)
    ransac_model = "homography"  # or "fundamental"
    ransac_px = 1.5
    max_missed = 3               # frames a track may be missed and still be re-identified
    sigma_px = 0.3               # pixel noise reported with each measurement (1 sigma)
    predict = true               # predict positions from the pose (INS) and the previous frame's centre range
    max_frames = 0               # stop after this many frames (0 = whole run)
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from oins.schema_types import Section


class VisionConfig(Section):
    """``[vision]``: Harris front end, matching and tracking parameters."""

    frame_rate_hz: float | None = Field(default=None, gt=0.0, le=100.0)
    harris_k: float = Field(default=0.04, ge=0.04, le=0.15)
    block_size: int = Field(default=5, ge=2, le=31)
    threshold_rel: float = Field(default=0.001, ge=0.0, lt=1.0)
    threshold_abs: float = Field(default=1e-8, ge=0.0)
    nms_radius_px: int = Field(default=3, ge=1, le=50)
    grid: tuple[Annotated[int, Field(ge=1, le=200)], Annotated[int, Field(ge=1, le=200)]] = (8, 6)  #: columns, rows
    max_per_cell: int = Field(default=12, ge=1, le=10000)
    subpixel: Literal["quadratic", "cornersubpix", "none"] = "quadratic"
    descriptor: Literal["orb", "sift"] = "orb"
    ratio: float = Field(default=0.8, gt=0.0, le=1.0)
    max_distance: float | None = Field(default=64.0, gt=0.0)
    window_px: float = Field(default=40.0, ge=0.0)
    ransac_model: Literal["homography", "fundamental"] = "homography"
    ransac_px: float = Field(default=1.5, gt=0.0, le=50.0)
    max_missed: int = Field(default=3, ge=0, le=100)
    sigma_px: float = Field(default=0.3, gt=0.0, le=50.0)
    predict: bool = True
    max_frames: int = Field(default=0, ge=0)

    def tracker(self):
        """The :class:`oins.vision.tracks.Tracker` these settings describe."""
        from oins.vision import harris
        from oins.vision.descriptors import DescriptorParams
        from oins.vision.tracks import Tracker, TrackerParams

        det = harris.HarrisParams(k=self.harris_k, block_size=self.block_size, threshold_rel=self.threshold_rel,
                                  threshold_abs=self.threshold_abs,
                                  nms_radius_px=self.nms_radius_px, subpixel=self.subpixel, grid=tuple(self.grid),
                                  max_per_cell=self.max_per_cell)
        max_d = self.max_distance
        if self.descriptor == "sift" and max_d is not None and max_d < 100:
            max_d = None  # an ORB-sized limit would reject every SIFT match
        tp = TrackerParams(ratio=self.ratio, max_distance=max_d, window_px=self.window_px or None,
                           model=self.ransac_model, ransac_px=self.ransac_px, max_missed=self.max_missed)
        return Tracker(det, DescriptorParams(kind=self.descriptor), tp)
