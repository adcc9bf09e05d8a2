"""The views of a detector-evaluation split (``oins dataset --split``): the same ground seen
another way, each paired with its reference frame.

A split takes the route's frames as references (the camera poses of the truth trajectory)
and adds, per reference, variant views of the same ground:

``viewpoint`` (:data:`VIEWPOINT_VARIANTS`)
    the camera moved about the ground point seen at the reference's image centre: its
    range scaled by 0.75 and 1.25 (other altitudes), the aircraft banked by -15 and +15 deg
    about its nose (seed: 15 deg in turns), and moved along track so that the frames
    overlap by 80 % and 60 % of their along-track footprint;
``illumination`` (:data:`ILLUMINATION_VARIANTS`)
    the reference pose at other hours (08:00 and 16:00 local mean solar time of the
    scenario's start date, local time = UTC + longitude / 15 deg per hour) and seasons (the
    same UTC instant 91 and 182 days later), rendered with the scenario's
    ``route.start_time_utc`` changed accordingly: the images differ wherever the renderer's
    light depends on the UTC time (a variant equal to the reference time is left out).

This is the simulator's side (dataset generation): it reads the truth trajectory and the
mesh freely; nothing here feeds an estimator.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import dataclass

import numpy as np

from oins import earth
from oins.errors import ValidationError
from oins.rotations import C_nb_from_euler, euler_from_C_nb

SPLITS = ("sequence", "viewpoint", "illumination")

#: (name, kind, value): kind "range" scales the range to the centre ground point, "bank"
#: adds a roll angle (deg), "overlap" moves along track to this along-track overlap.
VIEWPOINT_VARIANTS = (
    ("range x0.75", "range", 0.75),
    ("range x1.25", "range", 1.25),
    ("bank -15 deg", "bank", -15.0),
    ("bank +15 deg", "bank", 15.0),
    ("overlap 80 %", "overlap", 0.8),
    ("overlap 60 %", "overlap", 0.6),
)

#: (name, kind, value): kind "solar_hour" = local mean solar hour on the start date,
#: "days" = the same UTC instant so many days later.
ILLUMINATION_VARIANTS = (
    ("08:00 solar", "solar_hour", 8.0),
    ("16:00 solar", "solar_hour", 16.0),
    ("+91 days", "days", 91.0),
    ("+182 days", "days", 182.0),
)


def check_split(name: str) -> str:
    """``name`` if it is one of :data:`SPLITS`, else :class:`ValidationError` naming ``--split``."""
    if name not in SPLITS:
        raise ValidationError("--split", " | ".join(SPLITS), name)
    return name


@dataclass
class BodyPose:
    """A body pose: ECEF position (3,) m and ``C_eb`` (3, 3)."""

    r_e_m: np.ndarray
    C_eb: np.ndarray

    def geodetic_and_euler(self, ellipsoid):
        """``(lat_rad, lon_rad, h_m, roll_rad, pitch_rad, heading_rad)`` of the pose."""
        lat, lon, h = earth.ecef_to_geodetic(*self.r_e_m, ellipsoid)
        C_nb = earth.C_en(lat, lon).T @ self.C_eb
        roll, pitch, heading = euler_from_C_nb(C_nb)
        return float(lat), float(lon), float(h), float(roll), float(pitch), float(heading)


def _along_track_fov_rad(camera) -> float:
    """Field of view along the body's nose axis: the image axis the nose projects on."""
    nose_c = camera.C_bc.T @ np.array([0.0, 1.0, 0.0])
    return camera.hfov_rad if abs(nose_c[0]) >= abs(nose_c[1]) else camera.vfov_rad


def viewpoint_pose(body: BodyPose, ground_e_m: np.ndarray, camera, ellipsoid, kind: str, value: float) -> BodyPose:
    """A viewpoint variant of the reference ``body`` pose (see the module docstring).

    ``ground_e_m`` (3,) ECEF m is the terrain point seen at the reference's image centre.
    """
    cam = body.r_e_m + body.C_eb @ camera.lever_arm_b_m
    if kind == "range":
        cam_new = ground_e_m + value * (cam - ground_e_m)
        return BodyPose(body.r_e_m + (cam_new - cam), body.C_eb)
    lat, lon, h, roll, pitch, heading = body.geodetic_and_euler(ellipsoid)
    C_en = earth.C_en(lat, lon)
    if kind == "bank":
        C_eb = C_en @ C_nb_from_euler(roll + math.radians(value), pitch, heading)
        return BodyPose(body.r_e_m.copy(), C_eb)
    if kind == "overlap":
        rng = float(np.linalg.norm(cam - ground_e_m))
        footprint = 2.0 * rng * math.tan(0.5 * _along_track_fov_rad(camera))
        along_e = C_en @ np.array([math.sin(heading), math.cos(heading), 0.0])
        return BodyPose(body.r_e_m + (1.0 - value) * footprint * along_e, body.C_eb)
    raise ValidationError("viewpoint variant kind", "range, bank or overlap", kind)


def illumination_start(start_utc: dt.datetime, lon_deg: float, kind: str, value: float) -> dt.datetime:
    """The ``route.start_time_utc`` of an illumination variant (see the module docstring)."""
    if kind == "days":
        return start_utc + dt.timedelta(days=value)
    if kind == "solar_hour":
        midnight = start_utc.replace(hour=0, minute=0, second=0, microsecond=0)
        return midnight + dt.timedelta(hours=value - lon_deg / 15.0)
    raise ValidationError("illumination variant kind", "solar_hour or days", kind)
