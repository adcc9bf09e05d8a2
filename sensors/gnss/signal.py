"""Signal level, jamming and tracking noise.

C/N0 against elevation: ``cn0 = cn0_zenith - low_loss (1 - sin E)^2`` (antenna gain
roll-off plus path loss; 48 -> 38 dB-Hz at 5 deg by default).

Jamming (broadband, spectral separation coefficient ``Q = 1``): a jammer of J/S (dB,
relative to a reference signal of ``CN0_REF_DBHZ``) adds ``J / (Q Rc)`` to the noise
density, so ``cn0_eff = cn0 - 10 log10(1 + 10^((JS + CN0_REF) / 10) / (Q Rc))``
(Kaplan & Hegarty, Understanding GPS, eq 9.25). GLONASS (Rc = 0.511 Mchip/s) loses 3 dB
more than GPS (1.023 Mchip/s).

Code noise, early-late DLL (Kaplan & Hegarty eq 5.73)::

    sigma = chip_m sqrt( B_L d / (2 cn0) (1 + 2 / (T cn0 (2 - d))) )

Range-rate noise of an FLL (Kaplan & Hegarty eq 5.102), ``lambda`` the carrier wavelength::

    sigma = lambda / (2 pi T) sqrt( 4 F B_fll / cn0 (1 + 1 / (T cn0)) ),  F = 1
"""

from __future__ import annotations

import math

import numpy as np

from oins.sensors.gnss import C_MPS

CN0_REF_DBHZ = 45.0
CHIP_RATE_GPS_HZ = 1.023e6
CHIP_RATE_GLO_HZ = 0.511e6
COHERENT_S = 0.02
Q_JAM = 1.0


def cn0_dbhz(el_rad, zenith_dbhz: float, low_loss_db: float):
    """Nominal C/N0, dB-Hz, at elevation ``el_rad``."""
    return zenith_dbhz - low_loss_db * (1.0 - np.sin(np.maximum(el_rad, 0.0))) ** 2


def jamming_loss_db(js_db, chip_rate_hz):
    """C/N0 loss, dB, caused by a jammer of J/S ``js_db`` (relative to a 45 dB-Hz signal)."""
    j_over_n0 = 10.0 ** ((np.asarray(js_db, dtype=float) + CN0_REF_DBHZ) / 10.0)
    return 10.0 * np.log10(1.0 + j_over_n0 / (Q_JAM * np.asarray(chip_rate_hz, dtype=float)))


def code_sigma_m(cn0, chip_rate_hz, bandwidth_hz: float, spacing_chips: float):
    """DLL thermal code noise 1-sigma, m."""
    c = 10.0 ** (np.asarray(cn0, dtype=float) / 10.0)
    chip_m = C_MPS / np.asarray(chip_rate_hz, dtype=float)
    d = spacing_chips
    return chip_m * np.sqrt(bandwidth_hz * d / (2.0 * c) * (1.0 + 2.0 / (COHERENT_S * c * (2.0 - d))))


def rate_sigma_mps(cn0, carrier_hz, bandwidth_hz: float):
    """FLL range-rate noise 1-sigma, m/s."""
    c = 10.0 ** (np.asarray(cn0, dtype=float) / 10.0)
    lam = C_MPS / np.asarray(carrier_hz, dtype=float)
    return lam / (2.0 * math.pi * COHERENT_S) * np.sqrt(4.0 * bandwidth_hz / c * (1.0 + 1.0 / (COHERENT_S * c)))
