"""First-order Gauss-Markov sequences (shared by the sensor error models: GNSS, baro)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter


def gauss_markov(shape: tuple[int, ...], dt_s: float, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """Unit-variance stationary first-order Gauss-Markov sequences along axis 0, shape ``shape``.

    ``x_k = a x_{k-1} + sqrt(1 - a^2) w_k`` with ``a = exp(-dt / tau)``; ``x_0 ~ N(0, 1)``.
    """
    a = float(np.exp(-dt_s / tau_s))
    w = rng.standard_normal(shape)
    w[1:] *= np.sqrt(1.0 - a * a)
    return lfilter([1.0], [1.0, -a], w, axis=0)
