"""Scenario models of the GNSS subsystem: the ``[gnss]`` table and the GNSS ``[[faults]]``.

Imported by :mod:`oins.scenarios.schema`. All times of faults are seconds since the
scenario start; ``end_s`` omitted means "until the end of the flight".
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, model_validator

from oins.schema_types import Section as _Strict


class Gnss(_Strict):
    """``[gnss]``: receiver, constellations, simulated error model (seed section 2.2 and introduction)
    and the receiver's own error budget (``spp_*``, :mod:`oins.sensors.gnss.error_budget`).

    The simulation keys (``iono_residual``, ``tropo_residual``, ``multipath_*``, ``sis_sigma_m``,
    ...) set the errors put into the pseudoranges; the receiver's reported sigmas, SPP and RAIM
    never read them. The ``spp_*`` keys
    are what the receiver assumes (its reported ``sigma_pr_m``, the SPP weights and RAIM
    thresholds); their defaults are datasheet values, not the simulation's.
    ``iono_night_zenith_m`` / ``iono_day_zenith_m`` play the broadcast Klobuchar coefficients:
    the truth is that model times ``1 + residual``, and the receiver corrects with the model
    (as a receiver does with the coefficients of the navigation message).
    """

    almanac: str | list[str] | None = None  #: user almanac file(s); replace the packaged default of their system
    systems: list[Literal["GPS", "GLONASS"]] = Field(default=["GPS", "GLONASS"], min_length=1)
    rate_hz: float = Field(default=1.0, gt=0.0, le=100.0)
    elevation_mask_deg: float = Field(default=5.0, ge=-5.0, le=60.0)
    airframe_mask: bool = False  #: mask satellites below the antenna's horizon (top antenna, body z)
    antenna_mask_deg: float = Field(default=0.0, ge=-30.0, le=45.0)  #: elevation cut-off above the body x-y plane
    oscillator: Literal["TCXO", "OCXO"] = "TCXO"
    clock_bias0_s: float | None = None  #: initial receiver clock bias; None draws it (sigma 10 us)
    clock_drift0_sps: float | None = None  #: initial frequency offset; None draws it (oscillator's sigma)
    glonass_isb_m: float = 15.0  #: GLONASS-minus-GPS receiver inter-system bias
    iono_night_zenith_m: float = Field(default=3.0, ge=0.0)
    iono_day_zenith_m: float = Field(default=15.0, ge=0.0)
    iono_residual: float = Field(default=0.25, ge=0.0, le=1.0)  #: rms fraction left after the receiver's model
    tropo_residual: float = Field(default=0.10, ge=0.0, le=1.0)
    multipath_zenith_m: float = Field(default=0.2, ge=0.0)
    multipath_low_m: float = Field(default=1.6, ge=0.0)  #: extra sigma towards the horizon (e-folding 10 deg)
    multipath_tau_s: float = Field(default=20.0, gt=0.0)
    sis_sigma_m: float = Field(default=0.5, ge=0.0)  #: per-satellite clock/ephemeris error (constant per run)
    cn0_zenith_dbhz: float = Field(default=48.0, gt=0.0, le=60.0)
    cn0_low_loss_db: float = Field(default=12.0, ge=0.0, le=40.0)
    tracking_threshold_dbhz: float = Field(default=28.0, gt=0.0, le=50.0)  #: a tracked signal is lost below this
    acquisition_threshold_dbhz: float = Field(default=32.0, gt=0.0, le=55.0)  #: a lost one is re-acquired above this
    reacquisition_time_s: float = Field(default=5.0, ge=0.0, le=600.0)  #: ... after being above it this long
    dll_bandwidth_hz: float = Field(default=0.5, gt=0.0, le=10.0)
    correlator_spacing_chips: float = Field(default=0.5, gt=0.0, le=1.0)
    fll_bandwidth_hz: float = Field(default=2.0, gt=0.0, le=20.0)
    raim_pfa: float = Field(default=1e-3, gt=0.0, lt=0.5)  #: RAIM false-alarm probability per epoch
    raim: bool = True
    # -- the receiver's own error budget (estimator assumptions, datasheet one-sigma values):
    # its reported sigma_pr_m and the SPP / RAIM weights. Never taken from the simulation keys
    # above; sources in oins.sensors.gnss.error_budget.
    spp_iono_residual_fraction: float = Field(default=0.5, ge=0.0, le=1.0)  #: rms Klobuchar residual / model delay
    spp_iono_common_share: float = Field(default=0.8, ge=0.0, le=1.0)  #: share of that variance common to all satellites
    spp_tropo_residual_fraction: float = Field(default=0.05, ge=0.0, le=1.0)  #: rms tropo model residual / model delay
    spp_tropo_common_share: float = Field(default=0.8, ge=0.0, le=1.0)
    spp_multipath_zenith_m: float = Field(default=0.13, ge=0.0)  #: multipath sigma 0.13 + 0.53 exp(-E / 10 deg) m (DO-229D)
    spp_multipath_low_m: float = Field(default=0.53, ge=0.0)
    spp_sis_sigma_gps_m: float = Field(default=2.4, ge=0.0)  #: signal-in-space (URA index 0)
    spp_sis_sigma_glonass_m: float = Field(default=5.0, ge=0.0)

    @model_validator(mode="after")
    def _thresholds(self):
        if self.acquisition_threshold_dbhz < self.tracking_threshold_dbhz:
            raise ValueError("acquisition_threshold_dbhz must be >= tracking_threshold_dbhz")
        return self

    def almanac_paths(self) -> list[str]:
        if self.almanac is None:
            return []
        return [self.almanac] if isinstance(self.almanac, str) else list(self.almanac)


class _Fault(_Strict):
    start_s: float = Field(ge=0.0)
    end_s: float | None = None

    @model_validator(mode="after")
    def _order(self):
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError("end_s must be after start_s")
        return self


class GnssWaveFault(_Fault):
    """Wave-structure pseudorange error on one satellite (seed eq 22): c0 + c1 t + c2 t^2, t from start_s."""

    kind: Literal["gnss_wave"]
    system: Literal["GPS", "GLONASS"] = "GPS"
    prn: int = Field(ge=1, le=63)
    c0_m: float = 0.0
    c1_mps: float = 0.0
    c2_mps2: float = 0.0


class GnssStepFault(_Fault):
    """A pseudorange step on one satellite."""

    kind: Literal["gnss_step"]
    system: Literal["GPS", "GLONASS"] = "GPS"
    prn: int = Field(ge=1, le=63)
    step_m: float


class GnssJammingFault(_Fault):
    """A jammer: J/S (relative to a 45 dB-Hz signal) ramps from js_start_db at start_s to js_end_db at ramp_end_s."""

    kind: Literal["gnss_jamming"]
    js_start_db: float = Field(default=10.0, ge=-50.0, le=120.0)
    js_end_db: float = Field(default=50.0, ge=-50.0, le=120.0)
    ramp_end_s: float | None = None  #: default end_s; one of the two is needed for a ramp

    @model_validator(mode="after")
    def _ramp_end(self):
        # "the end of the flight" was the end of the run: --duration changed the J/S at every time
        if self.ramp_end_s is None and self.end_s is None and self.js_start_db != self.js_end_db:
            raise ValueError("a J/S ramp (js_start_db != js_end_db) needs ramp_end_s or end_s "
                             "(the end of the run would make the ramp depend on --duration)")
        return self


class GnssSpoofingFault(_Fault):
    """A coherent spoofer: all signals consistent with a false position = truth + offset0 + rate * (t - start)."""

    kind: Literal["gnss_spoofing"]
    offset0_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    offset_rate_enu_mps: tuple[float, float, float] = (5.0, 0.0, 0.0)


GNSS_FAULTS = (GnssWaveFault, GnssStepFault, GnssJammingFault, GnssSpoofingFault)

#: A GNSS ``[[faults]]`` entry, told apart by its ``kind``.
GnssFault = Annotated[Union[GnssWaveFault, GnssStepFault, GnssJammingFault, GnssSpoofingFault], Field(discriminator="kind")]
