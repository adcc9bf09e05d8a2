"""The scenario's ``[camera]`` section (a pydantic model imported by ``oins.scenarios.schema``).

Keys (all optional)::

    [camera]
    width_px = 640               # the seed's TV channel is 1920 x 1280; 640 x 480 is the fast default
    height_px = 480
    hfov_deg = 64.0              # horizontal field of view; square pixels, so the vertical one follows
    frame_rate_hz = 2.0
    dist_coeffs = [0, 0, 0, 0, 0]        # OpenCV order k1, k2, p1, p2, k3
    lever_arm_b_m = [0.0, 0.0, 0.0]      # camera centre from the body origin, body axes (x right, y nose, z up)
    boresight_deg = [0.0, 0.0, 0.0]      # mount misalignment: rotation vector about the camera axes
    noise_sigma_dn = 0.0         # additive Gaussian sensor noise, grey levels (0..255)
    blur_sigma_px = 0.0          # Gaussian blur (optics / motion), pixels
    jpeg_quality = 0             # 1..100 to pass frames through JPEG compression (0 = off)
    backend = "osmesa"           # or "egl" (EGL multisamples, which blurs depth at edges)
    znear_m = 100.0              # near plane: the 24-bit depth buffer resolves ~z^2 / (znear 2^24), 1 cm at 4 km
    zfar_m = 200000.0
    preview_frames = 3           # frames `oins fly` writes as PNG into frames/ (0 = none)

Calibration errors (seed 2.3, eq 24-32): the keys above are the NOMINAL camera, the one
the estimator assumes (:meth:`oins.render.camera.PinholeCamera.from_config`); the renderer
and the truth scoring use the TRUE camera, nominal + these errors
(:meth:`~oins.render.camera.PinholeCamera.true_from_config`); all default to 0::

    focal_error_ppm = 0.0                # fx and fy of the truth = nominal (1 + ppm 1e-6) (pixels stay square)
    principal_point_error_px = [0.0, 0.0]    # (du, dv) added to the nominal principal point, px
    boresight_error_deg = [0.0, 0.0, 0.0]    # rotation vector about the nominal camera axes:
                                         # C_bc_true = C_bc_nominal R(boresight_error_deg)
    dist_coeffs_error = [0, 0, 0, 0, 0]  # added to dist_coeffs (OpenCV order)
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from oins.schema_types import Section


class CameraConfig(Section):
    """``[camera]``: pinhole camera, mount and image effects."""

    width_px: int = Field(default=640, ge=16, le=8192)
    height_px: int = Field(default=480, ge=16, le=8192)
    hfov_deg: float = Field(default=64.0, gt=1.0, lt=170.0)
    frame_rate_hz: float = Field(default=2.0, gt=0.0, le=100.0)
    dist_coeffs: list[float] = Field(default_factory=lambda: [0.0] * 5, min_length=4, max_length=5)
    lever_arm_b_m: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    boresight_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    noise_sigma_dn: float = Field(default=0.0, ge=0.0, le=100.0)
    blur_sigma_px: float = Field(default=0.0, ge=0.0, le=50.0)
    jpeg_quality: int = Field(default=0, ge=0, le=100)
    backend: Literal["osmesa", "egl"] = "osmesa"
    znear_m: float = Field(default=100.0, gt=0.0)
    zfar_m: float = Field(default=200000.0, gt=0.0)
    preview_frames: int = Field(default=3, ge=0, le=10000)
    # calibration errors: the truth is the nominal camera above plus these (see the module docstring)
    focal_error_ppm: float = Field(default=0.0, ge=-1e5, le=1e5)
    principal_point_error_px: list[float] = Field(default_factory=lambda: [0.0, 0.0], min_length=2, max_length=2)
    boresight_error_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    dist_coeffs_error: list[float] = Field(default_factory=lambda: [0.0] * 5, min_length=4, max_length=5)

    @model_validator(mode="after")
    def _check(self):
        if not self.zfar_m > self.znear_m:
            raise ValueError("zfar_m must exceed znear_m")
        if any(abs(x) > 0.25 * max(self.width_px, self.height_px) for x in self.principal_point_error_px):
            raise ValueError("principal_point_error_px must stay within a quarter of the image size")
        if any(abs(x) > 10.0 for x in self.boresight_error_deg):
            raise ValueError("boresight_error_deg: each component within +-10 deg (a calibration error, "
                             "not a mount: use boresight_deg)")
        return self

    @property
    def has_calibration_error(self) -> bool:
        """True when the true camera differs from the nominal one."""
        return bool(self.focal_error_ppm or any(self.principal_point_error_px) or any(self.boresight_error_deg)
                    or any(self.dist_coeffs_error))
