"""Bounds of a mean NEES over a correlated sequence (oins.fusion.scoring.mean_chi2_bounds)."""

import numpy as np
from scipy import signal

from oins.fusion.scoring import integrated_autocorr_time, mean_chi2_bounds


def _ar1(rng, phi: float, shape) -> np.ndarray:
    """Unit-variance AR(1) sequences along the last axis."""
    e = rng.normal(size=shape) * np.sqrt(1.0 - phi**2)
    return signal.lfilter([1.0], [1.0, -phi], e, axis=-1)


def test_autocorrelation_time_of_white_and_ar1_sequences():
    rng = np.random.default_rng(11)
    assert integrated_autocorr_time(rng.normal(size=50_000)) < 1.1
    for phi in (0.5, 0.9):
        tau = integrated_autocorr_time(_ar1(rng, phi, 400_000))
        assert abs(tau / ((1 + phi) / (1 - phi)) - 1.0) < 0.1


def test_effective_bounds_cover_the_mean_of_correlated_nees():
    """300 runs of 3000 epochs of a consistent but correlated NEES (chi-square 3 of AR(1) errors,
    phi 0.98: the NEES's own correlation time about 50 epochs): the run's mean NEES lies inside
    its effective 95 % bounds in 85-99 % of the runs (at a true 95 %, 300 runs fall in 91-98 %
    with probability 0.999; the estimated correlation time is a little short), inside the
    independent-epoch bounds in under half of them."""
    rng = np.random.default_rng(5)
    runs, n = 300, 3000
    z = _ar1(rng, 0.98, (runs, 3, n))
    nees = np.sum(z**2, axis=1)
    inside = inside_naive = 0
    for v in nees:
        b = mean_chi2_bounds(v, 3)
        m = float(np.mean(v))
        inside += b["bounds_95_effective"][0] <= m <= b["bounds_95_effective"][1]
        inside_naive += b["bounds_95"][0] <= m <= b["bounds_95"][1]
        assert b["effective_samples"] < n / 10
    assert 0.85 <= inside / runs <= 0.99
    assert inside_naive / runs < 0.5
