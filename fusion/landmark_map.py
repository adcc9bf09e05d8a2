"""The map the filter built: every reference point (landmark) it used, with its covariance.

The thesis's "mapping" (картирование): a landmark of the camera rows
(:mod:`oins.fusion.camera_model`) is a terrain point whose ECEF position is a filter state.
When its slot is freed (track lost or rejected) and, at the end of a run, for the slots
still in use, :class:`LandmarkMap` records the filter's estimate and its 3 x 3 covariance
(ECEF, taken from the filter's ``P`` before the landmark is marginalized out), the first
and last time it was measured and how often. This module is estimator-side: it sees only
the filter's state; the scoring against the truth is :func:`oins.scenarios.mapping.score_landmarks`.

Refined with the final camera calibration (:meth:`LandmarkMap.refine_with_calibration`):
the calibration errors (focal length, principal point, boresight) are random constants, and a
landmark dropped at ``t0`` is measured no more, so the later data inform it only through
them. With ``G = P_lc P_cc(t0)^-1`` kept at the drop, the calibration estimate at the end
``c(T)`` (covariance ``P_cc(T)``) gives the smoothed landmark (Rauch-Tung-Striebel for a
constant: Gaussian conditioning on the better calibration)::

    X_s = X - G (c(t0) - c(T)),   P_s = P - G P_cc(t0) G^T + G P_cc(T) G^T

(errors "estimated minus true"; the boresight difference is the rotation vector of
``R(T)^T R(t0)``). What the later data say of the INS pose at ``t0`` (which the landmark
shares) is not used: only the constant part is smoothed. Early landmarks gain most: on the
seed route the calibration converges over tens of minutes.

Conversions: geodetic position on the run's ellipsoid; covariance rotated into the local
ENU axes at the landmark, ``P_enu = C_ne P_e C_en``; the 1-sigma horizontal ellipse from
the eigen-decomposition of its EN block (semi-axes in m, orientation of the major axis as
an azimuth, degrees clockwise from north in [0, 180)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oins import earth

#: How a landmark's record ended (``end`` column of ``landmarks.csv``).
END_LOST, END_REJECTED, END_ACTIVE = 0, 1, 2
END_NAMES = {END_LOST: "lost", END_REJECTED: "rejected", END_ACTIVE: "active at end"}

#: Columns of ``landmarks.csv``: estimate (geodetic on the run's ellipsoid and ECEF), ENU
#: covariance (m^2), 1-sigma ellipse, times, observations; the ``err_*`` / ``nees`` columns
#: are the scoring's (NaN where no truth is known).
LANDMARK_COLUMNS = (
    "id", "track_id", "slot", "t_first_s", "t_last_s", "n_obs", "end",
    "lat_deg", "lon_deg", "h_m", "x_e_m", "y_e_m", "z_e_m",
    "cov_ee_m2", "cov_en_m2", "cov_eu_m2", "cov_nn_m2", "cov_nu_m2", "cov_uu_m2",
    "sigma_major_m", "sigma_minor_m", "major_azimuth_deg", "sigma_up_m",
    "err_e_m", "err_n_m", "err_u_m", "nees",
)


@dataclass
class LandmarkRecord:
    """One landmark as the filter left it: ``X_e_m`` (3,) ECEF m, ``P_e_m2`` (3, 3) ECEF m^2
    (NaN for the "known points" baseline, which has no landmark states)."""

    id: int
    track_id: int
    slot: int
    t_first_s: float
    t_last_s: float
    n_obs: int
    end: int
    X_e_m: np.ndarray
    P_e_m2: np.ndarray
    #: the landmark's link to the camera calibration when it was recorded (None without those states)
    calib: "CalibrationLink | None" = None
    #: the estimate and covariance as recorded, before :meth:`LandmarkMap.refine_with_calibration`
    X_recorded_e_m: np.ndarray | None = None
    P_recorded_e_m2: np.ndarray | None = None


@dataclass
class CalibrationLink:
    """What a landmark record keeps of the calibration states at its drop: ``gain`` (3, 6)
    ``P_lc P_cc^-1`` (ECEF m per calibration error: focal, principal point u, v px, boresight
    rad), ``explained_m2`` (3, 3) ``gain P_cc gain^T``, and the estimates then: ``intr_px``
    (3,) and the boresight correction ``R`` (3, 3)."""

    gain: np.ndarray
    explained_m2: np.ndarray
    intr_px: np.ndarray
    R: np.ndarray

    @classmethod
    def from_filter(cls, P_lc, P_cc, intr_px, R) -> "CalibrationLink":
        """From the filter's cross-covariance (3, 6) and calibration covariance (6, 6)."""
        gain = np.linalg.solve(np.asarray(P_cc, float), np.asarray(P_lc, float).T).T
        return cls(gain, gain @ np.asarray(P_lc, float).T, np.array(intr_px, float), np.array(R, float))


def horizontal_ellipse(P_en_m2) -> tuple[float, float, float]:
    """1-sigma ellipse of a (2, 2) east-north covariance (m^2): (semi-major m, semi-minor m,
    azimuth of the major axis, degrees clockwise from north in [0, 180))."""
    P = np.asarray(P_en_m2, float)
    if not np.all(np.isfinite(P)):
        return float("nan"), float("nan"), float("nan")
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    e, n = V[:, 1]  # major axis (largest eigenvalue last)
    az = math.degrees(math.atan2(e, n)) % 180.0
    return math.sqrt(max(w[1], 0.0)), math.sqrt(max(w[0], 0.0)), az


class LandmarkMap:
    """Collects :class:`LandmarkRecord` s in the order the landmarks ended (``records``)."""

    def __init__(self, ellipsoid: earth.Ellipsoid):
        self.ellipsoid = ellipsoid
        self.records: list[LandmarkRecord] = []
        #: the landmarks still in use at the end: their record ids (k,) and joint ECEF covariance
        #: (3k, 3k) m^2 with the cross-covariances (they share the INS error at their starts)
        self.final_ids = np.zeros(0, int)
        self.final_P_e_m2 = np.zeros((0, 0))

    def add(self, track_id: int, slot: int, t_first_s: float, t_last_s: float, n_obs: int, end: int,
            X_e_m, P_e_m2, calib: CalibrationLink | None = None) -> LandmarkRecord:
        r = LandmarkRecord(len(self.records), int(track_id), int(slot), float(t_first_s), float(t_last_s), int(n_obs),
                           int(end), np.array(X_e_m, float).reshape(3), np.array(P_e_m2, float).reshape(3, 3), calib)
        self.records.append(r)
        return r

    def __len__(self) -> int:
        return len(self.records)

    def refine_with_calibration(self, intr_px, R, P_cc) -> int:
        """Smooth the recorded landmarks with the final calibration estimate (``intr_px`` (3,),
        boresight correction ``R`` (3, 3), covariance ``P_cc`` (6, 6); see the module's
        docstring). Returns how many records changed; the recorded values stay in
        ``X_recorded_e_m`` / ``P_recorded_e_m2``."""
        from oins.rotations import rotvec_from_dcm

        P_cc = np.asarray(P_cc, float)
        n = 0
        for r in self.records:
            link = r.calib
            if link is None or r.X_recorded_e_m is not None:
                continue
            dc = np.concatenate([link.intr_px - np.asarray(intr_px, float),
                                 rotvec_from_dcm(np.asarray(R, float).T @ link.R)])
            r.X_recorded_e_m, r.P_recorded_e_m2 = r.X_e_m, r.P_e_m2
            r.X_e_m = r.X_e_m - link.gain @ dc
            P = r.P_e_m2 - link.explained_m2 + link.gain @ P_cc @ link.gain.T
            r.P_e_m2 = 0.5 * (P + P.T)
            n += 1
        return n

    def as_recorded(self) -> "LandmarkMap":
        """The same map with every landmark as recorded (before any refinement)."""
        out = LandmarkMap(self.ellipsoid)
        out.final_ids, out.final_P_e_m2 = self.final_ids, self.final_P_e_m2
        for r in self.records:
            X = r.X_e_m if r.X_recorded_e_m is None else r.X_recorded_e_m
            P = r.P_e_m2 if r.P_recorded_e_m2 is None else r.P_recorded_e_m2
            out.records.append(LandmarkRecord(r.id, r.track_id, r.slot, r.t_first_s, r.t_last_s, r.n_obs, r.end, X, P))
        return out

    def positions_e_m(self) -> np.ndarray:
        """(N, 3) ECEF estimates, m."""
        return np.array([r.X_e_m for r in self.records], float).reshape(-1, 3)

    def covariances_e_m2(self) -> np.ndarray:
        """(N, 3, 3) ECEF covariances, m^2."""
        return np.array([r.P_e_m2 for r in self.records], float).reshape(-1, 3, 3)

    def geodetic(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat_rad, lon_rad, h_m) arrays (N,) on the run's ellipsoid."""
        X = self.positions_e_m()
        lat, lon, h = earth.ecef_to_geodetic(X[:, 0], X[:, 1], X[:, 2], self.ellipsoid)
        return np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)

    def enu_rotations(self) -> np.ndarray:
        """(N, 3, 3) ``C_en`` (ENU -> ECEF) at each landmark."""
        lat, lon, _ = self.geodetic()
        return np.array([earth.C_en(a, b) for a, b in zip(lat, lon)], float).reshape(-1, 3, 3)

    def covariances_enu_m2(self) -> np.ndarray:
        """(N, 3, 3) covariances in the local ENU axes at each landmark, m^2."""
        C = self.enu_rotations()
        return np.einsum("kji,kjl,klm->kim", C, self.covariances_e_m2(), C)

    def table(self, err_enu_m=None, nees=None) -> np.ndarray:
        """Rows of :data:`LANDMARK_COLUMNS` (N, 27); ``err_enu_m`` (N, 3) and ``nees`` (N,) from the scoring."""
        n = len(self.records)
        if n == 0:
            return np.zeros((0, len(LANDMARK_COLUMNS)))
        lat, lon, h = self.geodetic()
        P = self.covariances_enu_m2()
        ell = np.array([horizontal_ellipse(p[:2, :2]) for p in P])
        err = np.full((n, 3), np.nan) if err_enu_m is None else np.asarray(err_enu_m, float)
        nz = np.full(n, np.nan) if nees is None else np.asarray(nees, float)
        meta = np.array([(r.id, r.track_id, r.slot, r.t_first_s, r.t_last_s, r.n_obs, r.end) for r in self.records],
                        float)
        return np.column_stack([
            meta, np.degrees(lat), np.degrees(lon), h, self.positions_e_m(),
            P[:, 0, 0], P[:, 0, 1], P[:, 0, 2], P[:, 1, 1], P[:, 1, 2], P[:, 2, 2],
            ell, np.sqrt(np.maximum(P[:, 2, 2], 0.0)), err, nz])


#: ``%`` formats of the columns of ``landmarks.csv``.
LANDMARK_FORMATS = (["%d", "%d", "%d", "%.3f", "%.3f", "%d", "%d", "%.10f", "%.10f", "%.4f"]
                    + ["%.4f"] * 3 + ["%.6g"] * 6 + ["%.4f", "%.4f", "%.2f", "%.4f"] + ["%.4f"] * 3 + ["%.4f"])

__all__ = ["LandmarkMap", "LandmarkRecord", "LANDMARK_COLUMNS", "LANDMARK_FORMATS", "horizontal_ellipse",
           "END_LOST", "END_REJECTED", "END_ACTIVE", "END_NAMES"]
