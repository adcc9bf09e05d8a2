"""The scenario's ``[filter]`` section: the tightly coupled error-state Kalman filter.

Example (all keys optional; the section's presence turns the ``filter`` stage on)::

    [filter]
    pseudorange = true            # GNSS pseudorange rows
    pseudorange_rate = true       # GNSS pseudorange-rate rows
    baro = true                   # baro height rows (when the run has baro data)
    gate_probability = 1e-3       # false-alarm probability of the innovation tests
    propagation_step_s = 0.5      # covariance propagation step (divides the GNSS interval)
    camera = true                 # pixel rows of tracked reference points (with [camera])
    camera_landmarks = "states"   # "states" (EKF-SLAM, consistent) | "known" (baseline: points taken as known)
    camera_measurements = "tracker"  # "tracker" (rendered frames, Harris front end) | "exact" (test mode)
    max_landmarks = 24            # active reference points (3 states each)
    pixel_sigma_px = 0.5          # the front end's pixel noise, 1 sigma (its datasheet)
    landmark_update_every = 1     # a landmark updates the filter in every N-th frame (its errors are correlated)
    map_sigma_m = 10.0            # onboard height map error at a landmark, 1 sigma (its datasheet)
    map_bias_sigma_m = 0.0        # > 0: the map error's part correlated over map_bias_correlation_m, a field of states (off)
    map_bias_correlation_m = 2000.0  # its lattice spacing (the map's correlation length)
    map_field_nodes = 25          # node slots of that field (a camera footprint spans up to 5 x 5)
    camera_calibration = true     # focal length, principal point, boresight as states
    refine_landmarks = true       # landmarks.csv smoothed with the final calibration (landmark_map.py)
    radar_altimeter = true        # radar altimeter rows against the onboard map (with [radar_altimeter])
    fade_min_tracks = 12          # fading vision: fewer tracks than this in a frame ...
    fade_frames = 4               # ... for 4 frames running raises vision_fade (as many above: vision_recovered)
    imu_misalignment_states = true   # IMU misalignment (gyro, accelerometer triads) as 6 states
    integrity = true              # GNSS integrity monitor: wave errors, spoofing, jamming, protection levels
    reacquisition = true          # GNSS back after a 30 s gap, all gated out but self-consistent: re-open P

Every assumption of the filter is here or in the ``[imu]`` grade's datasheet presets (its
one-sigma values, not the drawn realization; scaled by ``process_noise_scale``): the
pseudorange error model, the receiver's oscillator class, the pixel noise, the map's and
the radar altimeter's sigmas. None is read from the simulator's settings (``[gnss]``
error keys, the drawn errors, the renderer's depth or the truth); a user may set them
wrong on purpose (``noise_assumption_scale`` multiplies every sigma at once).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from oins.schema_types import Section


class FilterConfig(Section):
    """``[filter]``: measurement rows, gating, initial sigmas, tuning."""

    pseudorange: bool = True
    pseudorange_rate: bool = True
    baro: bool = True
    gate_probability: float = Field(default=1e-3, gt=0.0, lt=0.5)
    propagation_step_s: float = Field(default=0.5, gt=0.0, le=10.0)
    initial_position_sigma_m: float = Field(default=5.0, gt=0.0)
    initial_velocity_sigma_mps: float = Field(default=0.1, gt=0.0)
    initial_tilt_sigma_deg: float = Field(default=0.05, gt=0.0, le=30.0)
    initial_heading_sigma_deg: float = Field(default=0.3, gt=0.0, le=180.0)
    initial_clock_bias_sigma_m: float = Field(default=30.0, gt=0.0)
    initial_clock_drift_sigma_mps: float = Field(default=1.0, gt=0.0)
    initial_isb_sigma_m: float = Field(default=10.0, gt=0.0)
    baro_bias_sigma_m: float = Field(default=150.0, gt=0.0)  #: initial; covers QNH and temperature errors
    baro_bias_random_walk_m_sqrts: float = Field(default=0.1, ge=0.0)
    baro_sigma_m: float = Field(default=1.0, gt=0.0)  #: white noise of a baro row
    isb_random_walk_m_sqrts: float = Field(default=1e-3, ge=0.0)
    iono_tau_s: float = Field(default=1800.0, gt=0.0)  #: correlation time of the common iono model error
    tropo_tau_s: float = Field(default=3600.0, gt=0.0)  #: ... of the common tropo model error
    process_noise_scale: float = Field(default=1.0, gt=0.0, le=1e4)  #: multiplies the IMU noise PSDs
    #: multiplies the pseudorange rows' sigmas in the update (not in the gate): the multipath
    #: left in the rows is correlated over ~20 s, not white
    pr_sigma_scale: float = Field(default=2.0, gt=0.0, le=100.0)
    rate_sigma_scale: float = Field(default=1.0, gt=0.0, le=100.0)
    #: one pseudorange-error state per satellite (the slow part of its error: signal in space,
    #: per-satellite iono / tropo residuals), the rows keeping code noise and multipath
    satellite_bias_states: bool = True
    satellite_bias_tau_s: float = Field(default=600.0, gt=0.0)
    #: one more state per satellite for its signal-in-space error (broadcast orbit and clock:
    #: ``sis_sigma_m``, correlated over ``sis_tau_s``, the hours between ephemeris uploads); the
    #: ``satellite_bias_tau_s`` state then keeps only the iono / tropo residuals, which change in
    #: minutes. Without it the whole slow error decorrelates in 600 s and the filter averages a
    #: satellite's orbit error away over an hour's pass
    satellite_sis_states: bool = False
    sis_tau_s: float = Field(default=7200.0, gt=0.0)
    #: re-open the position/clock covariance when GNSS returns from a gap and its pseudoranges,
    #: consistent among themselves, all fail the gate (oins.fusion.reacquisition)
    reacquisition: bool = True
    reacquisition_gap_s: float = Field(default=30.0, gt=0.0)  #: the GNSS gap (no pseudorange) that arms it
    reacquisition_window_s: float = Field(default=120.0, gt=0.0)  #: how long it stays armed after the gap
    #: the IMU's misalignment (3 small angles per triad, gyro and accelerometer) as 6 random-constant
    #: states with the grade's datasheet sigma as prior; false: folded into the scale-factor sigmas
    #: (the misalignment then has no state, and the attitude turns optimistic after turns:
    #: README, Filter)
    imu_misalignment_states: bool = True
    seed_initial_errors: bool = True  #: draw the initial position/velocity errors from the initial sigmas
    #: multiplies every noise assumption of the filter (its sigma keys, the IMU grade's sigmas,
    #: the clock's): 2 or 0.5 to study a filter whose datasheets are wrong by that factor
    noise_assumption_scale: float = Field(default=1.0, gt=0.0, le=100.0)
    # -- GNSS error model: the receiver's datasheet and the filter's assumptions --
    oscillator: Literal["TCXO", "OCXO"] = "TCXO"  #: receiver clock class (its PSDs)
    dll_bandwidth_hz: float = Field(default=0.5, gt=0.0, le=10.0)  #: code loop (receiver datasheet)
    correlator_spacing_chips: float = Field(default=0.5, gt=0.0, le=1.0)
    multipath_zenith_m: float = Field(default=0.2, ge=0.0)  #: assumed multipath, 1 sigma at zenith
    multipath_low_m: float = Field(default=1.6, ge=0.0)  #: ... extra towards the horizon (e-folding 10 deg)
    #: its correlation time (an airborne antenna's multipath: tens of seconds), for the spoofing
    #: test's window (oins.fusion.gnss_integrity)
    multipath_tau_s: float = Field(default=20.0, gt=0.0, le=3600.0)
    sis_sigma_m: float = Field(default=0.6, ge=0.0)  #: signal in space (orbit + clock), GPS SPS typical
    iono_residual: float = Field(default=0.25, ge=0.0, le=1.0)  #: rms fraction of the delay left by the broadcast model
    iono_common_share: float = Field(default=0.8, ge=0.0, le=1.0)  #: of its variance, common to all satellites
    tropo_residual: float = Field(default=0.10, ge=0.0, le=1.0)
    tropo_common_share: float = Field(default=0.8, ge=0.0, le=1.0)
    # -- camera rows (oins.fusion.camera_model) --
    camera: bool = True
    camera_landmarks: Literal["states", "known"] = "states"
    camera_measurements: Literal["tracker", "exact"] = "tracker"
    #: test mode only: white noise the simulator adds to the exact pixels, px (not an assumption)
    exact_pixel_noise_px: float = Field(default=0.0, ge=0.0, le=50.0)
    max_landmarks: int = Field(default=24, ge=1, le=200)
    landmark_min_obs: int = Field(default=3, ge=1, le=1000)  #: a track seen this often may become a landmark
    landmark_births_per_frame: int = Field(default=4, ge=1, le=200)
    landmark_margin_px: float = Field(default=24.0, ge=0.0)  #: new landmarks this far inside the image
    #: a landmark's pixels update the filter in every N-th frame only (staggered by slot); the
    #: tracker's errors are correlated over several frames (README, Vision in the filter)
    landmark_update_every: int = Field(default=1, ge=1, le=100)
    pixel_sigma_px: float = Field(default=0.5, gt=0.0, le=50.0)
    #: the onboard map's height error at a landmark's start, 1 sigma, m: independent from point to
    #: point, or, with ``map_bias_sigma_m``, the point's own part (grid interpolation, relief between nodes)
    map_sigma_m: float = Field(default=10.0, gt=0.0)
    #: > 0: the part of the map's error correlated over ``map_bias_correlation_m`` (an SRTM-like map
    #: errs in kilometre-long waves), 1 sigma, m: a field of node states on a lattice of that
    #: spacing, bilinear between nodes (:mod:`oins.fusion.map_field`), shared by the landmarks
    #: started in a cell; ``map_field_nodes`` slots, the farthest node given up when full
    map_bias_sigma_m: float = Field(default=0.0, ge=0.0)
    map_bias_correlation_m: float = Field(default=2000.0, gt=0.0, le=1e6)
    map_field_nodes: int = Field(default=25, ge=4, le=400)
    camera_calibration: bool = True
    focal_sigma_px: float = Field(default=5.0, gt=0.0)  #: prior of the focal-length error
    principal_point_sigma_px: float = Field(default=5.0, gt=0.0)
    boresight_sigma_deg: float = Field(default=0.2, gt=0.0, le=30.0)
    #: the map's landmarks smoothed with the final calibration estimate (oins.fusion.landmark_map);
    #: false: each as the filter left it when it was dropped
    refine_landmarks: bool = True
    #: fading vision (oins.fusion.vision_fade): faded below this many tracks in a frame ...
    fade_min_tracks: int = Field(default=12, ge=1, le=100000)
    #: ... for this many frames running (recovered after as many at or above it)
    fade_frames: int = Field(default=4, ge=1, le=10000)
    # -- radar altimeter rows (oins.fusion.radalt_model) --
    radar_altimeter: bool = True
    radalt_rate_hz: float = Field(default=1.0, gt=0.0, le=100.0)
    radalt_sigma_floor_m: float = Field(default=0.5, gt=0.0)  #: datasheet noise: floor + fraction * range
    radalt_sigma_fraction: float = Field(default=0.002, ge=0.0, le=1.0)
    radalt_beam_half_angle_deg: float = Field(default=20.0, gt=0.0, lt=80.0)
    radalt_bias_sigma_m: float = Field(default=15.0, gt=0.0)  #: map error + unmapped relief, 1 sigma
    radalt_bias_tau_s: float = Field(default=120.0, gt=0.0)  #: its correlation time, s ...
    #: ... or, when set, its correlation length along the track, m (the map error is a function of
    #: position: the Gauss-Markov time constant is then this over the filter's ground speed)
    radalt_bias_correlation_m: float | None = Field(default=None, gt=0.0, le=1e6)
    #: no radar-altimeter row while 5.3 horizontal sigmas (the reach of its statistical
    #: linearization grid) exceed this: the map then says next to nothing, at K x 49 ranges a row
    radalt_max_reach_m: float = Field(default=3000.0, gt=0.0, le=1e5)

    # -- GNSS integrity monitor (oins.fusion.gnss_integrity) --
    integrity: bool = True
    integrity_risk: float = Field(default=1e-7, gt=0.0, lt=0.1)  #: per epoch, sets the fault-free K factors
    missed_detection_probability: float = Field(default=1e-3, gt=0.0, lt=0.5)  #: of the fault hypotheses
    wave_window_s: float = Field(default=30.0, gt=0.0, le=3600.0)  #: window of the innovation-sequence test
    wave_false_alarm: float = Field(default=1e-6, gt=0.0, lt=0.1)  #: per satellite and test
    max_wave_satellites: int = Field(default=4, ge=0, le=20)  #: wave-state slots (also <= m - 4)
    wave_sigma_m: float = Field(default=5.0, gt=0.0)  #: prior of the error state added at detection
    wave_rate_sigma_mps: float = Field(default=0.2, gt=0.0)
    wave_accel_sigma_mps2: float = Field(default=1e-3, gt=0.0)
    wave_accel_psd_m2ps5: float = Field(default=1e-10, ge=0.0)  #: white noise driving the acceleration
    wave_recovered_rate_mps: float = Field(default=0.01, gt=0.0)  #: a slot is released only with a rate sigma below this
    spoofing_window_s: float = Field(default=10.0, gt=0.0, le=3600.0)
    spoofing_false_alarm: float = Field(default=1e-6, gt=0.0, lt=0.1)  #: per epoch
    spoofing_readmit_s: float = Field(default=30.0, gt=0.0, le=3600.0)  #: consistent this long before GNSS is readmitted
    jamming_cn0_loss_db: float = Field(default=3.0, gt=0.0, le=60.0)  #: median C/N0 loss that reports jamming
    cn0_zenith_dbhz: float = Field(default=48.0, gt=0.0, le=60.0)  #: nominal C/N0 at zenith (antenna/receiver datasheet)
    cn0_low_loss_db: float = Field(default=12.0, ge=0.0, le=40.0)  #: ... lost towards the horizon

    def with_noise_scaled(self) -> "FilterConfig":
        """This configuration with every sigma key times ``noise_assumption_scale`` (random-walk
        and residual keys too; ``process_noise_scale`` squared), the scale then set to 1."""
        k = self.noise_assumption_scale
        if k == 1.0:
            return self
        upd = {name: getattr(self, name) * k for name in type(self).model_fields
               if (("sigma" in name or "random_walk" in name or "residual" in name
                    or (name.startswith("multipath") and name.endswith("_m")))
                   and isinstance(getattr(self, name), float))}
        upd["iono_residual"] = min(1.0, upd["iono_residual"])
        upd["tropo_residual"] = min(1.0, upd["tropo_residual"])
        upd["process_noise_scale"] = self.process_noise_scale * k**2
        upd["noise_assumption_scale"] = 1.0
        return self.model_copy(update=upd)
