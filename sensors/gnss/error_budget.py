"""The receiver's own pseudorange error budget: its datasheet assumptions, never the simulation's.

The simulated errors (:mod:`.iono` and :mod:`.tropo` residuals, :mod:`.multipath`, the
signal-in-space error, all set by the ``[gnss]`` simulation keys ``iono_residual``,
``tropo_residual``, ``multipath_*``, ``sis_sigma_m``) are the simulator's secrets. What the
receiver reports as the one-sigma of a corrected pseudorange (``sigma_pr_m`` of
:class:`oins.sensors.gnss.receiver.GnssMeasurements`) and what SPP + RAIM weight with
(:func:`oins.fusion.spp.spp_track`) come from this model instead. It is evaluated on the
receiver's outputs only: the code-tracking noise the receiver derives from its measured
C/N0 (its own DLL settings, :func:`oins.sensors.gnss.signal.code_sigma_m`), the elevation,
the system, and the iono / tropo corrections the receiver itself applies (``I_i``,
``T_i``, m); its parameters are the ``[gnss] spp_*`` keys::

    sigma_i^2 = code_i^2 + mp(E_i)^2 + sis_s^2 + (1 - c_I) f_I^2 I_i^2 + (1 - c_T) f_T^2 T_i^2
    R = diag(sigma^2) + c_I f_I^2 I I^T + c_T f_T^2 T T^T

``f_I, f_T``: rms model residual as a fraction of the model delay; ``c_I, c_T``: the share of
that variance common to all satellites (a scale error of the model, e.g. a wrong vertical
TEC); ``mp(E) = zenith + low exp(-E / 10 deg)``; ``sis_s`` per system.

Defaults: datasheet values for a single-frequency GPS L1 C/A + GLONASS L1OF receiver with
the broadcast Klobuchar ionosphere and a standard (Saastamoinen) troposphere:

- ``spp_iono_residual_fraction = 0.5``: the Klobuchar model removes at least 50 % of the
  rms ionospheric delay (IS-GPS-200, 20.3.3.5.2.5; Klobuchar 1987, IEEE TAES 23(3));
  RTKLIB's SPP weights with the same factor (``ERR_BRDCI = 0.5``, ``pntpos.c``).
- ``spp_tropo_residual_fraction = 0.05``: RTCA DO-229D A.4.2.4 gives the tropospheric
  model a vertical one-sigma of 0.12 m, 5 % of the 2.4 m sea-level zenith delay.
- ``spp_multipath_zenith_m = 0.13``, ``spp_multipath_low_m = 0.53``: the airborne multipath
  model of RTCA DO-229D J.2.4, ``0.13 + 0.53 exp(-E / 10 deg)`` m (for carrier-smoothed
  code: optimistic for raw code).
- ``spp_sis_sigma_gps_m = 2.4``: URA index 0 (IS-GPS-200 20.3.3.3.1.3, ``URA <= 2.4 m``; RTKLIB
  takes the index's upper bound). ``spp_sis_sigma_glonass_m = 5.0``: GLONASS L1OF broadcasts
  no URA; RTKLIB's ``ERREPH_GLO = 5.0`` m.
- ``spp_iono_common_share = 0.8``, ``spp_tropo_common_share = 0.8``: no datasheet states
  them; the estimator's modelling choice (the Klobuchar and standard-atmosphere errors are
  mostly a scale error of one vertical profile, common to the receiver's sky).

:func:`simulation_matched_keys` gives the ``spp_*`` values equal to the simulated error
model: for the "estimator tuned to the simulator" figures and the statistical tests of the
estimators' consistency, reported beside (never instead of) the datasheet figures; the
pipeline never calls it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oins.sensors.gnss import iono, multipath, tropo

#: The ``[gnss]`` keys of the budget, in the order of :class:`PseudorangeErrorBudget`'s fields.
KEYS = ("spp_iono_residual_fraction", "spp_iono_common_share", "spp_tropo_residual_fraction", "spp_tropo_common_share",
        "spp_multipath_zenith_m", "spp_multipath_low_m", "spp_sis_sigma_gps_m", "spp_sis_sigma_glonass_m")


@dataclass(frozen=True)
class PseudorangeErrorBudget:
    """One-sigma assumptions of the receiver / SPP (module docstring); fractions and shares
    dimensionless, sigmas in m. The defaults live in :class:`oins.sensors.gnss.config.Gnss`
    (:meth:`from_config`)."""

    iono_fraction: float
    iono_common_share: float
    tropo_fraction: float
    tropo_common_share: float
    multipath_zenith_m: float
    multipath_low_m: float
    sis_gps_m: float
    sis_glonass_m: float

    @classmethod
    def from_config(cls, cfg) -> "PseudorangeErrorBudget":
        """The budget of a ``[gnss]`` section (its ``spp_*`` keys only)."""
        return cls(*(float(getattr(cfg, k)) for k in KEYS))

    @property
    def iono_common(self) -> float:
        """rms relative common (scale) error of the receiver's iono model, ``f_I sqrt(c_I)``."""
        return self.iono_fraction * float(np.sqrt(self.iono_common_share))

    @property
    def tropo_common(self) -> float:
        """rms relative common (scale) error of the receiver's tropo model, ``f_T sqrt(c_T)``."""
        return self.tropo_fraction * float(np.sqrt(self.tropo_common_share))

    def sigma_m(self, code_sigma_m, el_rad, glonass, iono_corr_m, tropo_corr_m) -> np.ndarray:
        """One-sigma of the satellite-independent error of corrected pseudoranges, m.

        Parameters (broadcasting arrays): code_sigma_m the receiver's code-tracking noise, m;
        el_rad elevation, rad; glonass bool; iono_corr_m, tropo_corr_m the receiver's own
        model delays, m. The common parts are in :meth:`covariance`.
        """
        si = self.iono_fraction * np.sqrt(1.0 - self.iono_common_share)
        st = self.tropo_fraction * np.sqrt(1.0 - self.tropo_common_share)
        mp = multipath.sigma_m(np.maximum(el_rad, np.radians(1.0)), self.multipath_zenith_m, self.multipath_low_m)
        sis = np.where(glonass, self.sis_glonass_m, self.sis_gps_m)
        return np.sqrt(code_sigma_m**2 + mp**2 + (si * iono_corr_m) ** 2 + (st * tropo_corr_m) ** 2 + sis**2)

    def covariance(self, sigma_m, iono_corr_m, tropo_corr_m) -> np.ndarray:
        """(m, m) covariance of one epoch's corrected pseudoranges from their independent
        one-sigmas ``sigma_m`` (m,) (:meth:`sigma_m`) and the receiver's model delays (m,)."""
        return pseudorange_covariance(sigma_m, iono_corr_m, tropo_corr_m, self.iono_common, self.tropo_common)


def pseudorange_covariance(sigma_m, iono_corr_m, tropo_corr_m, iono_common: float, tropo_common: float):
    """(m, m) covariance of corrected pseudoranges of one epoch.

    ``diag(sigma^2) + iono_common^2 I I^T + tropo_common^2 T T^T`` with ``I, T`` the
    receiver's model delays (m,): the model scale errors are common to all satellites.
    """
    i = np.asarray(iono_corr_m, dtype=float)
    t = np.asarray(tropo_corr_m, dtype=float)
    return np.diag(np.asarray(sigma_m, dtype=float) ** 2) + iono_common**2 * np.outer(i, i) + tropo_common**2 * np.outer(t, t)


def simulation_matched_keys(cfg) -> dict:
    """``spp_*`` key values equal to the simulated error model of the ``[gnss]`` section ``cfg``
    (for figures and tests with the estimator tuned to the simulator; see the module docstring).

    Use as ``cfg.model_copy(update=simulation_matched_keys(cfg))``.
    """
    vals = (cfg.iono_residual, iono.MODEL_ERROR.common_share, cfg.tropo_residual, tropo.MODEL_ERROR.common_share,
            cfg.multipath_zenith_m, cfg.multipath_low_m, cfg.sis_sigma_m, cfg.sis_sigma_m)
    return dict(zip(KEYS, (float(v) for v in vals)))
