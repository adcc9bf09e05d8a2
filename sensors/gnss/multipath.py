"""Code multipath: elevation-dependent first-order Gauss-Markov error per satellite.

``sigma(E) = zenith_m + low_m exp(-E / 10 deg)`` (airframe and ground reflections grow
towards the horizon), correlation time ``tau_s``.
"""

from __future__ import annotations

import math

import numpy as np

from oins.sensors.gauss_markov import gauss_markov

E_FOLD_RAD = math.radians(10.0)


def sigma_m(el_rad, zenith_m: float, low_m: float):
    """Multipath 1-sigma, m, at elevation ``el_rad``."""
    return zenith_m + low_m * np.exp(-np.maximum(np.asarray(el_rad), 0.0) / E_FOLD_RAD)


def multipath_m(el_rad: np.ndarray, dt_s: float, tau_s: float, zenith_m: float, low_m: float,
                rng: np.random.Generator) -> np.ndarray:
    """Multipath errors, m, shape of ``el_rad`` (n_epochs, n_sats)."""
    return gauss_markov(el_rad.shape, dt_s, tau_s, rng) * sigma_m(el_rad, zenith_m, low_m)
