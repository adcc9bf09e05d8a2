"""GPS + GLONASS receiver model: visibility, pseudoranges and pseudorange rates.

For each epoch ``t`` (receive time, true GPS time) and satellite::

    rho   = | R3(w_e tau) r_sat(t - tau) - r_rx(t) |,   tau = rho / c   (light time + Sagnac)
    pr    = rho + b_rx - c dt_sv + I + T + MP + n_code + isb (GLONASS) + faults
    rate  = u . (R3 v_sat - v_rx) + d_rx - c dt_sv' + n_rate + fault rates

``b_rx, d_rx``: receiver clock (:mod:`.clock`); ``dt_sv``: satellite clock (almanac
af0/af1 plus a per-satellite signal-in-space error); ``I``: ionosphere (:mod:`.iono`);
``T``: troposphere (:mod:`.tropo`); ``MP``: multipath (:mod:`.multipath`);
``n_code, n_rate``: tracking noise at the C/N0 (:mod:`.signal`). The receiver reports
the corrections it would apply (almanac satellite clock, model ionosphere and
troposphere) and its own 1-sigma, so that ``pr_corrected = pr + sat_clock - iono_corr -
tropo_corr`` is ready for a position fix (and ``rate + sat_clock_rate`` for a velocity fix).
That 1-sigma (``sigma_pr_m``) and the covariance SPP weights with (:meth:`GnssMeasurements.covariance`)
come from the receiver's own error budget (:mod:`.error_budget`, the ``[gnss] spp_*`` keys,
datasheet values) evaluated on its outputs (C/N0, elevation, its corrections), never from
the simulated error parameters.

A satellite is *visible* above the elevation mask and, with airframe masking, above the
antenna's horizon tilted with the body (top-mounted antenna on body z, so a bank hides low
satellites on the raised wing); it is *tracked* (:func:`track_states`) while visible with
its C/N0 (after jamming) at or above the tracking threshold, and re-acquired after losing
lock once its C/N0 has stayed above the (higher) acquisition threshold for the
re-acquisition time. Satellite positions/velocities are reported in the
ECEF frame of the receive time (Sagnac rotation applied), in the scenario's datum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from oins import earth
from oins.rotations import C_nb_from_euler
from oins.sensors.gnss import C_MPS, clock, iono, multipath, signal, tropo
from oins.sensors.gnss.almanac import GLONASS, GPS, Almanac
from oins.sensors.gnss.config import Gnss
from oins.sensors.gnss.error_budget import PseudorangeErrorBudget
from oins.sensors.gnss.faults import jamming_js_db, satellite_fault, spoofing_offset
from oins.sensors.gnss.orbits import satellite_state

OMEGA_E_RADPS = 7.2921151467e-5
SYSTEM_ID = {GPS: 1, GLONASS: 2}

FLAG_TRACKED = 1
FLAG_AIRFRAME_MASKED = 2
FLAG_LOW_CN0 = 4
FLAG_FAULT = 8
FLAG_SPOOFED = 16


@dataclass
class ReceiverTruth:
    """Receiver trajectory at the GNSS epochs (inputs of :func:`simulate`).

    t_s (N,) s since scenario start; lat_rad, lon_rad, h_m (N,) on ``ellipsoid``;
    v_n_mps (N,3) ENU; C_nb (N,3,3) body-to-ENU (for airframe masking).
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n_mps: np.ndarray
    C_nb: np.ndarray
    ellipsoid: earth.Ellipsoid

    @classmethod
    def from_trajectory(cls, traj, t_s: np.ndarray) -> "ReceiverTruth":
        """Interpolate a :class:`oins.scenarios.trajectory.Trajectory` at the epochs ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        it = lambda a: np.interp(t, traj.t_s, a)  # noqa: E731
        heading = np.unwrap(traj.heading_rad)
        v = np.stack([it(traj.v_n_mps[:, k]) for k in range(3)], -1)
        C = C_nb_from_euler(it(traj.roll_rad), it(traj.pitch_rad), it(heading))
        return cls(t, it(traj.lat_rad), it(traj.lon_rad), it(traj.h_m), v, C, traj.ellipsoid)

    def ecef(self) -> tuple[np.ndarray, np.ndarray]:
        """(position (N,3) m, velocity (N,3) m/s) in ECEF of the ellipsoid's datum."""
        x, y, z = earth.geodetic_to_ecef(self.lat_rad, self.lon_rad, self.h_m, self.ellipsoid)
        return np.stack([x, y, z], -1), earth.v_enu_to_ecef(self.v_n_mps, self.lat_rad, self.lon_rad)


@dataclass
class GnssMeasurements:
    """Everything the receiver produced, as (N epochs, S satellites) arrays (NaN where not tracked)."""

    t_s: np.ndarray
    t_gps_s: np.ndarray
    system: np.ndarray  #: (S,) system id (1 GPS, 2 GLONASS)
    prn: np.ndarray  #: (S,) PRN or GLONASS slot
    channel: np.ndarray  #: (S,) GLONASS frequency channel (0 for GPS)
    visible: np.ndarray  #: (N,S) above the elevation mask (before airframe masking)
    tracked: np.ndarray
    flags: np.ndarray
    pr_m: np.ndarray
    rate_mps: np.ndarray
    cn0_dbhz: np.ndarray
    el_rad: np.ndarray
    az_rad: np.ndarray
    sat_pos_m: np.ndarray  #: (N,S,3)
    sat_vel_mps: np.ndarray
    sat_clock_m: np.ndarray  #: c * dt_sv from the almanac (the receiver adds it)
    sat_clock_rate_mps: np.ndarray  #: c * d(dt_sv)/dt from the almanac (af1)
    iono_corr_m: np.ndarray  #: the receiver's model ionosphere (it subtracts it)
    tropo_corr_m: np.ndarray
    sigma_pr_m: np.ndarray  #: the receiver's 1-sigma of the corrected pseudorange (its error budget)
    sigma_rate_mps: np.ndarray
    sigma_code_m: np.ndarray  #: (N,S) the receiver's code-tracking noise 1-sigma from its C/N0, m
    budget: PseudorangeErrorBudget  #: the receiver's own error budget (``[gnss] spp_*``)
    errors: dict = field(default_factory=dict)  #: truth error components (N,S), m
    rx_pos_m: np.ndarray | None = None  #: (N,3) true antenna ECEF
    rx_vel_mps: np.ndarray | None = None
    clock_bias_m: np.ndarray | None = None
    clock_drift_mps: np.ndarray | None = None
    isb_m: float = 0.0
    js_db: np.ndarray | None = None
    spoof_offset_enu_m: np.ndarray | None = None
    spoofed: np.ndarray | None = None
    datum: str = "WGS84"

    def covariance(self, k: int, cols, budget: PseudorangeErrorBudget | None = None) -> np.ndarray:
        """(m, m) covariance of the corrected pseudoranges of satellites ``cols`` at epoch ``k``:
        the receiver's own (:attr:`budget`), or that of ``budget`` on the same receiver outputs."""
        if budget is None:
            return self.budget.covariance(self.sigma_pr_m[k, cols], self.iono_corr_m[k, cols], self.tropo_corr_m[k, cols])
        glo = self.system[cols] == SYSTEM_ID[GLONASS]
        sig = budget.sigma_m(self.sigma_code_m[k, cols], self.el_rad[k, cols], glo, self.iono_corr_m[k, cols],
                             self.tropo_corr_m[k, cols])
        return budget.covariance(sig, self.iono_corr_m[k, cols], self.tropo_corr_m[k, cols])

    @property
    def pr_corrected_m(self) -> np.ndarray:
        """Pseudorange with the receiver's satellite-clock, iono and tropo corrections, (N,S) m."""
        return self.pr_m + self.sat_clock_m - self.iono_corr_m - self.tropo_corr_m

    def count_tracked(self, system: str) -> np.ndarray:
        """(N,) satellites of ``system`` tracked per epoch."""
        return np.sum(self.tracked[:, self.system == SYSTEM_ID[system]], axis=1)


def _rot3(theta):
    """(N,3,3) frame rotations about z by ``theta`` (N,): coordinates in a frame turned by theta."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], -2)


def geometry(system, rec, t_gps_s, rx_pos_m, rx_vel_mps, datum):
    """Light-time / Sagnac geometry of one satellite at N epochs.

    Returns range (N,), range rate (N,), satellite position (N,3) and velocity (N,3) in the
    receive-time ECEF frame, satellite clock (N,) s and clock rate (N,).
    """
    tau = np.full(len(t_gps_s), 0.075)
    for _ in range(3):
        p, v, clk, clk_dot = satellite_state(system, rec, t_gps_s - tau, datum)
        R = _rot3(OMEGA_E_RADPS * tau)
        p_rot = np.einsum("nij,nj->ni", R, p)
        rho = np.linalg.norm(p_rot - rx_pos_m, axis=1)
        tau = rho / C_MPS
    v_rot = np.einsum("nij,nj->ni", R, v)
    los = (p_rot - rx_pos_m) / rho[:, None]
    rate = np.einsum("ni,ni->n", los, v_rot - rx_vel_mps)
    return rho, rate, p_rot, v_rot, clk, clk_dot


def track_states(usable, cn0, t_s, track_dbhz: float, acq_dbhz: float, reacq_s: float) -> np.ndarray:
    """(N,S) tracking states with hysteresis.

    A tracked satellite stays tracked while it is usable (in view) and its C/N0 is at or
    above ``track_dbhz``. A lost one is re-acquired once it has been usable with C/N0 at or
    above ``acq_dbhz`` for ``reacq_s`` seconds. At the first epoch the receiver is warm:
    everything usable above ``acq_dbhz`` is tracked.
    """
    n, S = usable.shape
    out = np.zeros((n, S), dtype=bool)
    keep = usable & (cn0 >= track_dbhz)
    acq = usable & (cn0 >= acq_dbhz)
    state = acq[0].copy()
    since = np.where(acq[0], t_s[0] - reacq_s, np.inf)
    out[0] = state
    for k in range(1, n):
        since = np.where(acq[k], np.minimum(since, t_s[k]), np.inf)
        state = np.where(state, keep[k], acq[k] & (t_s[k] - since >= reacq_s))
        out[k] = state
    return out


def satellites(cfg: Gnss, almanacs: dict[str, Almanac]) -> list:
    """The receiver's satellite columns: ``(system name, almanac record)`` of every healthy
    satellite of ``cfg.systems``, GPS first (the S columns of :class:`GnssMeasurements`)."""
    return [(s, r) for s in (GPS, GLONASS) if s in cfg.systems and s in almanacs for r in almanacs[s].healthy()]


def satellite_ids(sats) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(system (S,), prn (S,), channel (S,))`` int arrays of :func:`satellites`' columns."""
    return (np.array([SYSTEM_ID[s] for s, _ in sats], dtype=int), np.array([r.id for _, r in sats], dtype=int),
            np.array([getattr(r, "channel", 0) for _, r in sats], dtype=int))


def simulate(cfg: Gnss, almanacs: dict[str, Almanac], truth: ReceiverTruth, t0_gps_s: float,
             rng_factory, faults=(), duration_s: float | None = None) -> GnssMeasurements:
    """Simulate the receiver at the epochs of ``truth``.

    Parameters
    ----------
    cfg : the ``[gnss]`` section.
    almanacs : ``{"GPS": Almanac, "GLONASS": Almanac}`` (systems not in ``cfg.systems`` are ignored).
    truth : receiver trajectory at the epochs.
    t0_gps_s : GPS seconds of scenario time 0.
    rng_factory : callable(stream name) -> np.random.Generator (independent named streams).
    faults : the scenario's faults (non-GNSS ones are ignored).
    """
    datum = truth.ellipsoid.name
    t = truth.t_s
    n = len(t)
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    t_gps = t0_gps_s + t
    rx_pos, rx_vel = truth.ecef()
    C_en = earth.C_en(truth.lat_rad, truth.lon_rad)  # (N,3,3)

    sats = satellites(cfg, almanacs)
    S = len(sats)
    system, prn, channel = satellite_ids(sats)
    is_glo = system == SYSTEM_ID[GLONASS]
    carrier = np.where(is_glo, iono.glonass_l1_hz(channel), iono.F_L1_HZ)
    chip_rate = np.where(is_glo, signal.CHIP_RATE_GLO_HZ, signal.CHIP_RATE_GPS_HZ)

    off_enu, off_rate_enu, spoofed = spoofing_offset(faults, t)
    spoof_pos = rx_pos + np.einsum("nij,nj->ni", C_en, off_enu)
    spoof_vel = rx_vel + np.einsum("nij,nj->ni", C_en, off_rate_enu)

    shape = (n, S)
    rho = np.empty(shape)
    rate = np.empty(shape)
    sat_pos = np.empty(shape + (3,))
    sat_vel = np.empty(shape + (3,))
    clk = np.empty(shape)
    clk_dot = np.empty(shape)
    for j, (s, rec) in enumerate(sats):
        rho[:, j], rate[:, j], sat_pos[:, j], sat_vel[:, j], clk[:, j], clk_dot[:, j] = geometry(
            s, rec, t_gps, rx_pos, rx_vel, datum)
        if spoofed.any():
            k = spoofed
            r2, rr2, p2, v2, _, _ = geometry(s, rec, t_gps[k], spoof_pos[k], spoof_vel[k], datum)
            rho[k, j], rate[k, j], sat_pos[k, j], sat_vel[k, j] = r2, rr2, p2, v2

    # look angles from the true position (the counterfeit sky replicates the real one)
    los_e = (sat_pos - rx_pos[:, None, :]) / rho[..., None]
    los_n = np.einsum("nji,nsj->nsi", C_en, los_e)
    el = np.arcsin(np.clip(los_n[..., 2], -1.0, 1.0))
    az = np.mod(np.arctan2(los_n[..., 0], los_n[..., 1]), 2.0 * math.pi)
    visible = el >= math.radians(cfg.elevation_mask_deg)
    masked = np.zeros(shape, dtype=bool)
    if cfg.airframe_mask:
        los_b = np.einsum("nji,nsj->nsi", truth.C_nb, los_n)
        masked = visible & (los_b[..., 2] < math.sin(math.radians(cfg.antenna_mask_deg)))

    # signal level and jamming
    js = jamming_js_db(faults, t, duration_s)
    cn0 = signal.cn0_dbhz(el, cfg.cn0_zenith_dbhz, cfg.cn0_low_loss_db)
    jammed = np.isfinite(js)
    if jammed.any():
        cn0 = cn0 - np.where(jammed[:, None], signal.jamming_loss_db(np.where(jammed, js, 0.0)[:, None], chip_rate), 0.0)
    usable = visible & ~masked
    tracked = track_states(usable, cn0, t, cfg.tracking_threshold_dbhz, cfg.acquisition_threshold_dbhz,
                           cfg.reacquisition_time_s)
    low = usable & ~tracked

    # error sources
    el_c = np.maximum(el, math.radians(1.0))
    iono_model = iono.KlobucharIono(cfg.iono_night_zenith_m, cfg.iono_day_zenith_m).delay_m(
        t_gps[:, None], truth.lat_rad[:, None], truth.lon_rad[:, None], el_c, az, carrier[None, :])
    tropo_model = tropo.delay_m(truth.lat_rad[:, None], truth.h_m[:, None], el_c)
    iono_true = iono_model * (1.0 + iono.MODEL_ERROR.draw(n, S, dt, cfg.iono_residual, rng_factory("gnss.iono")))
    tropo_true = tropo_model * (1.0 + tropo.MODEL_ERROR.draw(n, S, dt, cfg.tropo_residual, rng_factory("gnss.tropo")))
    mp = multipath.multipath_m(el_c, dt, cfg.multipath_tau_s, cfg.multipath_zenith_m, cfg.multipath_low_m,
                               rng_factory("gnss.multipath"))
    cn0_c = np.maximum(cn0, 10.0)
    rng_noise = rng_factory("gnss.noise")
    code_sigma = signal.code_sigma_m(cn0_c, chip_rate, cfg.dll_bandwidth_hz, cfg.correlator_spacing_chips)
    noise = rng_noise.standard_normal(shape) * code_sigma
    rate_sigma = signal.rate_sigma_mps(cn0_c, carrier, cfg.fll_bandwidth_hz)
    rate_noise = rng_factory("gnss.rate_noise").standard_normal(shape) * rate_sigma  # own stream: prefix-stable
    sis = rng_factory("gnss.sis").standard_normal(S) * cfg.sis_sigma_m

    osc = clock.OSCILLATORS[cfg.oscillator]
    rng_clk = rng_factory("gnss.clock")
    b0 = (cfg.clock_bias0_s if cfg.clock_bias0_s is not None else 1e-5 * rng_clk.standard_normal()) * C_MPS
    d0 = (cfg.clock_drift0_sps if cfg.clock_drift0_sps is not None
          else osc.freq_offset_sigma * rng_clk.standard_normal()) * C_MPS
    bias, drift = clock.simulate_clock(n, dt, osc, rng_clk, b0, d0)
    isb = np.where(is_glo, cfg.glonass_isb_m, 0.0)

    fault_pr = np.zeros(shape)
    fault_rate = np.zeros(shape)
    fault_on = np.zeros(shape, dtype=bool)
    sysname = {v: k for k, v in SYSTEM_ID.items()}
    for j in range(S):
        fault_pr[:, j], fault_rate[:, j], fault_on[:, j] = satellite_fault(faults, sysname[system[j]], prn[j], t)

    sat_clock_alm_m = C_MPS * clk
    pr = (rho + bias[:, None] + isb[None, :] - sat_clock_alm_m - sis[None, :] + iono_true + tropo_true + mp + noise
          + fault_pr)
    prr = rate + drift[:, None] - C_MPS * clk_dot + rate_noise + fault_rate

    flags = (tracked * FLAG_TRACKED + masked * FLAG_AIRFRAME_MASKED + (visible & low) * FLAG_LOW_CN0
             + fault_on * FLAG_FAULT + spoofed[:, None] * FLAG_SPOOFED).astype(int)
    nan = np.where(tracked, 1.0, np.nan)
    # what the receiver reports: its own error budget on its own outputs (C/N0, elevation, corrections)
    budget = PseudorangeErrorBudget.from_config(cfg)
    sigma = budget.sigma_m(code_sigma, el_c, is_glo[None, :], iono_model, tropo_model)
    errors = {
        "iono": iono_true, "iono_residual": iono_true - iono_model, "tropo": tropo_true,
        "tropo_residual": tropo_true - tropo_model, "multipath": mp, "code_noise": noise,
        "sis": np.broadcast_to(-sis, shape).copy(), "fault": fault_pr, "rate_noise": rate_noise,
    }
    return GnssMeasurements(
        t_s=t, t_gps_s=t_gps, system=system, prn=prn, channel=channel, visible=visible, tracked=tracked, flags=flags,
        pr_m=pr * nan, rate_mps=prr * nan, cn0_dbhz=cn0, el_rad=el, az_rad=az, sat_pos_m=sat_pos, sat_vel_mps=sat_vel,
        sat_clock_m=sat_clock_alm_m, sat_clock_rate_mps=C_MPS * clk_dot, iono_corr_m=iono_model, tropo_corr_m=tropo_model, sigma_pr_m=sigma,
        sigma_rate_mps=rate_sigma, sigma_code_m=code_sigma, budget=budget, errors=errors, rx_pos_m=rx_pos, rx_vel_mps=rx_vel, clock_bias_m=bias,
        clock_drift_mps=drift, isb_m=cfg.glonass_isb_m, js_db=js, spoof_offset_enu_m=off_enu, spoofed=spoofed,
        datum=datum,
    )


def ins_minus_gnss(meas: GnssMeasurements, nav_t_s, lat_rad, lon_rad, h_m, v_n_mps, ellipsoid: earth.Ellipsoid):
    """INS-predicted minus measured pseudoranges and rates (seed figures 30-31), (N,S) each, NaN if untracked.

    ``dpr = |r_sat - r_INS| - (pr_corrected - b_rx - isb)`` and
    ``drate = u . (v_sat - v_INS) - (rate - d_rx)``, the INS track interpolated at the GNSS
    epochs and the receiver clock (true bias ``b_rx``, drift ``d_rx``, inter-system bias)
    removed, so that the differences show the INS error projected on each line of sight
    plus the residual GNSS errors -- the measurements of a tightly coupled filter.
    """
    t = meas.t_s
    it = lambda a: np.interp(t, nav_t_s, a)  # noqa: E731
    lat, lon, h = it(lat_rad), it(lon_rad), it(h_m)
    v = np.stack([it(np.asarray(v_n_mps)[:, k]) for k in range(3)], -1)
    x, y, z = earth.geodetic_to_ecef(lat, lon, h, ellipsoid)
    r = np.stack([x, y, z], -1)
    ve = earth.v_enu_to_ecef(v, lat, lon)
    d = meas.sat_pos_m - r[:, None, :]
    rho = np.linalg.norm(d, axis=-1)
    rate = np.einsum("nsi,nsi->ns", d / rho[..., None], meas.sat_vel_mps - ve[:, None, :])
    isb = np.where(meas.system == SYSTEM_ID[GLONASS], meas.isb_m, 0.0)
    dpr = rho - (meas.pr_corrected_m - meas.clock_bias_m[:, None] - isb[None, :])
    drate = rate - (meas.rate_mps + meas.sat_clock_rate_mps - meas.clock_drift_mps[:, None])
    return dpr, drate
