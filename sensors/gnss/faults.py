"""GNSS faults of the scenario's ``[[faults]]``: their effect at given epochs.

- ``gnss_wave``: seed eq 22, ``d_rho = c0 + c1 t + c2 t^2`` (t from the fault's start) on
  one satellite's pseudorange, ``c1 + 2 c2 t`` on its rate.
- ``gnss_step``: a constant pseudorange offset on one satellite.
- ``gnss_jamming``: J/S in dB ramping linearly; several jammers add in power.
- ``gnss_spoofing``: a false receiver position ``truth + offset0 + rate (t - start)`` (ENU
  at the true position); all pseudoranges and rates follow it coherently.

Times are seconds since the scenario start; arrays have the shape of ``t_s`` (N,).
"""

from __future__ import annotations

import numpy as np

from oins.sensors.gnss.config import GnssJammingFault, GnssSpoofingFault, GnssStepFault, GnssWaveFault

#: J/S value meaning "no jammer", dB.
NO_JAMMING_DB = -np.inf


def _active(f, t_s):
    end = np.inf if f.end_s is None else f.end_s
    return (t_s >= f.start_s) & (t_s < end)


def gnss_faults(faults) -> list:
    """The GNSS faults among the scenario's faults (others are left to their subsystems)."""
    return [f for f in (faults or ()) if isinstance(f, (GnssWaveFault, GnssStepFault, GnssJammingFault, GnssSpoofingFault))]


def satellite_fault(faults, system: str, prn: int, t_s):
    """(pseudorange error (N,) m, rate error (N,) m/s, active (N,) bool) of wave/step faults on one satellite."""
    t = np.asarray(t_s, dtype=float)
    dpr = np.zeros_like(t)
    drate = np.zeros_like(t)
    active = np.zeros(t.shape, dtype=bool)
    for f in gnss_faults(faults):
        if not isinstance(f, (GnssWaveFault, GnssStepFault)) or f.system != system or f.prn != prn:
            continue
        on = _active(f, t)
        tau = t - f.start_s
        if isinstance(f, GnssWaveFault):
            dpr += np.where(on, f.c0_m + f.c1_mps * tau + f.c2_mps2 * tau**2, 0.0)
            drate += np.where(on, f.c1_mps + 2.0 * f.c2_mps2 * tau, 0.0)
        else:
            dpr += np.where(on, f.step_m, 0.0)
        active |= on
    return dpr, drate, active


def jamming_js_db(faults, t_s, duration_s: float | None = None):
    """Total J/S (N,) dB of the active jammers; ``-inf`` where none is active."""
    t = np.asarray(t_s, dtype=float)
    power = np.zeros_like(t)
    for f in gnss_faults(faults):
        if not isinstance(f, GnssJammingFault):
            continue
        on = _active(f, t)
        ramp_end = f.ramp_end_s if f.ramp_end_s is not None else (f.end_s if f.end_s is not None else duration_s)
        if ramp_end is None or ramp_end <= f.start_s:
            js = np.full_like(t, f.js_end_db)
        else:
            frac = np.clip((t - f.start_s) / (ramp_end - f.start_s), 0.0, 1.0)
            js = f.js_start_db + (f.js_end_db - f.js_start_db) * frac
        power += np.where(on, 10.0 ** (js / 10.0), 0.0)
    with np.errstate(divide="ignore"):
        return np.where(power > 0, 10.0 * np.log10(np.where(power > 0, power, 1.0)), NO_JAMMING_DB)


def spoofing_offset(faults, t_s):
    """(offset (N,3) m ENU, offset rate (N,3) m/s ENU, active (N,) bool) of the spoofer(s)."""
    t = np.asarray(t_s, dtype=float)
    off = np.zeros(t.shape + (3,))
    rate = np.zeros(t.shape + (3,))
    active = np.zeros(t.shape, dtype=bool)
    for f in gnss_faults(faults):
        if not isinstance(f, GnssSpoofingFault):
            continue
        on = _active(f, t)
        tau = (t - f.start_s)[:, None]
        off += np.where(on[:, None], np.asarray(f.offset0_enu_m) + np.asarray(f.offset_rate_enu_mps) * tau, 0.0)
        rate += np.where(on[:, None], np.asarray(f.offset_rate_enu_mps), 0.0)
        active |= on
    return off, rate, active
