"""Residual error of a delay model (ionosphere, troposphere) after the receiver's correction.

``truth = model * (1 + e)`` with ``e = e_c(t) + e_i(t)``: a part common to all satellites (a
scale error of the model, e.g. a wrong TEC or zenith delay) and an independent part per
satellite, each a first-order Gauss-Markov sequence. A total rms relative error ``r`` is
split as ``s_c = r sqrt(share)`` and ``s_i = r sqrt(1 - share)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oins.sensors.gauss_markov import gauss_markov


@dataclass(frozen=True)
class DelayModelError:
    """Parameters of the residual: common share of the variance and the two correlation times, s."""

    common_share: float
    tau_common_s: float
    tau_sat_s: float

    def split(self, residual: float) -> tuple[float, float]:
        """(common, independent) rms relative errors for a total rms relative error ``residual``."""
        return residual * math.sqrt(self.common_share), residual * math.sqrt(1.0 - self.common_share)

    def draw(self, n_epochs: int, n_sats: int, dt_s: float, residual: float, rng: np.random.Generator) -> np.ndarray:
        """Relative model errors ``e`` (n_epochs, n_sats) at epochs ``dt_s`` apart."""
        s_c, s_i = self.split(residual)
        rng_c, rng_i = rng.spawn(2)  # one stream each: a shorter run is a prefix of a longer one
        common = gauss_markov((n_epochs, 1), dt_s, self.tau_common_s, rng_c) * s_c
        per_sat = gauss_markov((n_epochs, n_sats), dt_s, self.tau_sat_s, rng_i) * s_i
        return common + per_sat
