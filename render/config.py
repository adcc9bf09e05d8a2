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

The sensor (:mod:`oins.render.sensor`, :mod:`oins.render.motion`): defaults are those of a
global-shutter 1/1.8" CMOS machine-vision sensor of the Sony IMX265 class (3.45 um pixels,
~10.5 ke- full well, ~2.4 e- read noise) behind an f/4 lens::

    sensor = "electrons"         # "electrons": exposure, photon (shot) and read noise in electrons,
                                 # quantized to 8 bits; "off": the lit image as rendered
    pixel_pitch_um = 3.45
    f_number = 4.0
    quantum_efficiency = 0.6     # band average, 400..700 nm
    full_well_e = 10500.0
    read_noise_e = 2.4           # rms, electrons
    gain_dn_per_e = 0.0          # DN per electron; 0 = 255 DN at full well
    exposure_s = 0.0             # fixed exposure time; 0 = automatic (the frame's 99th percentile
                                 # at exposure_target of full well, within exposure_max_s)
    exposure_target = 0.7
    exposure_max_s = 0.01
    color = "rgb"                # or "mono" (luminance, one noise draw, three equal channels)
    vignetting = 0.5             # share of the natural cos^4 falloff left by the lens (0 = none)
    motion_blur = true           # blur along the image motion during the exposure (truth poses)
    rolling_shutter_s = 0.0      # row readout time, top row to bottom row (0 = global shutter)
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from oins.schema_types import Section


class LightConfig(Section):
    """``[light]``: the sun, the sky and the air between the ground and the camera
    (:mod:`oins.render.sun`, :mod:`oins.render.lighting`, :mod:`oins.render.atmosphere`).

    Keys (all optional)::

        [light]
        model = "sun"            # "sun": shading, cast shadows and sky light computed at render time
                                 # from the terrain normals and the sun of the frame's UTC time;
                                 # "baked": the texture's fixed hill-shade (sun from the north-west)
        sun_step_s = 60.0        # the sun is evaluated on this time grid (0.25 deg of azimuth a minute)
        shadow_range_m = 4000.0  # how far beyond a tile a ridge may cast its shadow onto it (longer
                                 # shadows are cut, some up to a tile's width further than that)
        turbidity = 0.7          # atmospheric transmittance at zenith for the direct sun (0.6 hazy .. 0.8 clear)
        visibility_km = 30.0     # meteorological visibility at sea level (aerosol haze, scale height 1.2 km)
        haze = true              # aerial perspective: haze grows with the range through the air
    """

    model: Literal["sun", "baked"] = "sun"
    sun_step_s: float = Field(default=60.0, gt=0.0, le=3600.0)
    shadow_range_m: float = Field(default=4000.0, ge=0.0, le=50000.0)
    turbidity: float = Field(default=0.7, gt=0.3, lt=1.0)
    visibility_km: float = Field(default=30.0, gt=0.5, le=1000.0)
    haze: bool = True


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
    # the sensor (see the module docstring)
    sensor: Literal["electrons", "off"] = "electrons"
    pixel_pitch_um: float = Field(default=3.45, gt=0.1, le=100.0)
    f_number: float = Field(default=4.0, ge=0.5, le=64.0)
    quantum_efficiency: float = Field(default=0.6, gt=0.0, le=1.0)
    full_well_e: float = Field(default=10500.0, ge=100.0, le=1e7)
    read_noise_e: float = Field(default=2.4, ge=0.0, le=1000.0)
    gain_dn_per_e: float = Field(default=0.0, ge=0.0, le=100.0)
    exposure_s: float = Field(default=0.0, ge=0.0, le=10.0)
    exposure_target: float = Field(default=0.7, gt=0.0, le=1.0)
    exposure_max_s: float = Field(default=0.01, gt=0.0, le=10.0)
    color: Literal["rgb", "mono"] = "rgb"
    vignetting: float = Field(default=0.5, ge=0.0, le=1.0)
    motion_blur: bool = True
    rolling_shutter_s: float = Field(default=0.0, ge=0.0, le=1.0)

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
