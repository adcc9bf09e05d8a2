"""Receiver clock: two-state bias / drift model (seed eq 21: range error from the oscillator's
phase, range-rate error from its frequency offset).

Continuous model (states in metres and m/s)::

    b' = d + w_b,   d' = w_d,   S_b = c^2 h0 / 2,   S_d = c^2 2 pi^2 h_-2

with the oscillator's Allan-variance coefficients ``h0`` (white frequency) and ``h_-2``
(random-walk frequency) (Brown & Hwang, Introduction to Random Signals and Applied Kalman
Filtering, table 9.1). Discretised exactly over the step ``T``::

    Phi = [[1, T], [0, 1]],  Q = [[S_b T + S_d T^3/3, S_d T^2/2], [S_d T^2/2, S_d T]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oins.sensors.gnss import C_MPS


@dataclass(frozen=True)
class Oscillator:
    """Allan-variance coefficients and the 1-sigma initial frequency offset (s/s)."""

    name: str
    h0: float
    h_m2: float
    freq_offset_sigma: float


OSCILLATORS = {
    "TCXO": Oscillator("TCXO", 2e-19, 2e-20, 1e-7),
    "OCXO": Oscillator("OCXO", 8e-20, 4e-23, 1e-9),
}


def clock_psd(osc: Oscillator) -> tuple[float, float]:
    """(S_b m^2/s, S_d m^2/s^3)."""
    return C_MPS**2 * osc.h0 / 2.0, C_MPS**2 * 2.0 * math.pi**2 * osc.h_m2


def clock_transition(dt_s: float, osc: Oscillator) -> tuple[np.ndarray, np.ndarray]:
    """(Phi (2,2), Q (2,2)) of the bias [m] / drift [m/s] states over ``dt_s``."""
    sb, sd = clock_psd(osc)
    T = dt_s
    phi = np.array([[1.0, T], [0.0, 1.0]])
    q = np.array([[sb * T + sd * T**3 / 3.0, sd * T**2 / 2.0], [sd * T**2 / 2.0, sd * T]])
    return phi, q


def simulate_clock(n: int, dt_s: float, osc: Oscillator, rng: np.random.Generator,
                   bias0_m: float, drift0_mps: float) -> tuple[np.ndarray, np.ndarray]:
    """Bias (n,) m and drift (n,) m/s at ``n`` epochs ``dt_s`` apart, from the given initial values."""
    phi, q = clock_transition(dt_s, osc)
    L = np.linalg.cholesky(q)
    w = rng.standard_normal((n, 2)) @ L.T
    x = np.empty((n, 2))
    x[0] = (bias0_m, drift0_mps)
    for k in range(1, n):
        x[k] = phi @ x[k - 1] + w[k]
    return x[:, 0], x[:, 1]
