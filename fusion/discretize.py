"""Discretization of ``x' = F x + G w`` (w white, PSD Q) over a step T, and covariance propagation.

* ``Phi = exp(F T)``: by the truncated series of seed eq 38, ``sum_i (F T)^i / i!``
  (:func:`phi_series`), or by ``scipy.linalg.expm`` (:func:`phi_expm`).
* ``Qd = int_0^T Phi(s) G Q G^T Phi(s)^T ds``: by Van Loan's block exponential
  (:func:`qd_van_loan`) or by the matching series ``Qd = sum_k T^(k+1)/(k+1)! A_k``,
  ``A_0 = G Q G^T``, ``A_k = F A_(k-1) + A_(k-1) F^T`` (:func:`qd_series`).
* The seed's noise-input matrix ``Gamma = sum_i F^i T^(i+1) / (i+1)! G`` (eq 38's
  companion, :func:`gamma_series`) for a noise held constant over the step.

:class:`CovariancePropagator` owns ``P`` and propagates it at its own rate (seed 3.1:
extrapolation steps at their own rate, the step T recomputed at every tick).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from oins.errors import ValidationError


def _check(F, T):
    F = np.asarray(F, float)
    if F.ndim != 2 or F.shape[0] != F.shape[1]:
        raise ValidationError("F", "a square matrix", F.shape)
    if not (T > 0 and math.isfinite(T)):
        raise ValidationError("T", "a finite step > 0 s", T)
    return F


def _not_converged(F, T: float, max_order: int):
    return ValidationError("F * T", f"a step whose series converges within {max_order} terms (|F T| of order 1 "
                           "or less; use the 'expm' method)", f"max |F T| = {np.abs(F).max() * T:.3g}")


def phi_series(F, T: float, tol: float = 1e-16, max_order: int = 30) -> np.ndarray:
    """Transition matrix by the series of seed eq 38, summed until a term is below ``tol``
    relative to the first-order sum ``I + F T`` (largest entries, at least 1). Raises
    :class:`ValidationError` when ``max_order`` terms do not get there (``|F T|`` too large)."""
    F = _check(F, T)
    A = F * T
    out = np.eye(len(F)) + A
    term = A.copy()
    ref = max(1.0, np.abs(out).max())  # (I + F T may vanish: the identity's scale is the floor)
    for i in range(2, max_order + 1):
        term = term @ A
        term *= 1.0 / i
        out += term
        if np.abs(term).max() <= tol * ref:
            return out
    if np.abs(term).max() > tol * ref:
        raise _not_converged(F, T, max_order)
    return out


def phi_expm(F, T: float) -> np.ndarray:
    """Transition matrix ``expm(F T)``."""
    return expm(_check(F, T) * T)


def qd_van_loan(F, GQG, T: float):
    """``(Phi, Qd)`` by Van Loan's method (C. F. Van Loan, IEEE TAC 23(3), 1978).

    ``M = [[-F, GQG], [0, F^T]] T``; ``expm(M) = [[., E12], [0, E22]]``; ``Phi = E22^T``,
    ``Qd = Phi @ E12``.
    """
    F = _check(F, T)
    n = len(F)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = GQG
    M[n:, n:] = F.T
    E = expm(M * T)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def qd_series(F, GQG, T: float, tol: float = 1e-16, max_order: int = 30) -> np.ndarray:
    """``Qd`` by the series ``sum_k T^(k+1)/(k+1)! A_k`` (module docstring).

    ``A_k`` stays symmetric, so ``A_k = X + X^T`` with ``X = F A_(k-1)`` (one product a term).
    Raises :class:`ValidationError` when ``max_order`` terms do not converge.
    """
    F = _check(F, T)
    A = np.array(GQG, float)
    A = 0.5 * (A + A.T)
    coef = T
    out = coef * A
    ref = max(np.abs(out).max(), 1e-300)
    for k in range(1, max_order + 1):  # noqa: B007
        X = F @ A
        A = X + X.T
        coef *= T / (k + 1)
        term = coef * A
        out += term
        if np.abs(term).max() <= tol * ref:
            return out
        ref = np.abs(out).max()
    raise _not_converged(F, T, max_order)


def gamma_series(F, G, T: float, tol: float = 1e-16, max_order: int = 30) -> np.ndarray:
    """Noise-input matrix ``Gamma = int_0^T Phi(s) ds G`` by its series (raises
    :class:`ValidationError` when ``max_order`` terms do not converge)."""
    F = _check(F, T)
    n = len(F)
    term = np.eye(n) * T
    S = term.copy()
    for i in range(1, max_order + 1):
        term = term @ F * (T / (i + 1))
        S += term
        if np.max(np.abs(term)) <= tol * np.max(np.abs(S)):
            return S @ np.asarray(G, float)
    raise _not_converged(F, T, max_order)


def discretize(F, GQG, T: float, method: str = "series"):
    """``(Phi, Qd)`` by ``"series"`` (eq 38 and the matching Qd series) or ``"expm"`` (Van Loan)."""
    if method == "series":
        return phi_series(F, T), qd_series(F, GQG, T)
    if method == "expm":
        return qd_van_loan(F, GQG, T)
    raise ValidationError("method", "'series' or 'expm'", method)


class CovariancePropagator:
    """Owner of the error-state covariance between filter updates.

    Parameters
    ----------
    P0 : (n, n) initial covariance (symmetric, positive semi-definite)
    method : ``"series"`` or ``"expm"`` (see :func:`discretize`)
    """

    def __init__(self, P0, method: str = "series"):
        P0 = np.array(P0, float)
        if P0.ndim != 2 or P0.shape[0] != P0.shape[1] or not np.all(np.isfinite(P0)):
            raise ValidationError("P0", "a finite square matrix", getattr(P0, "shape", None))
        if np.any(np.diag(P0) < 0):
            raise ValidationError("P0", "non-negative variances on the diagonal", np.diag(P0).min())
        self.P = 0.5 * (P0 + P0.T)
        self.method = method
        self.t_s = 0.0

    def step(self, F, GQG, T: float) -> np.ndarray:
        """Propagate over ``T`` with ``F`` and ``G Q G^T`` held over the step; returns Phi."""
        Phi, Qd = discretize(F, GQG, T, self.method)
        P = Phi @ self.P @ Phi.T + Qd
        self.P = 0.5 * (P + P.T)
        if np.any(np.diag(self.P) < 0) or not np.all(np.isfinite(self.P)):
            raise ValidationError("P", "finite, non-negative variances after propagation", None, f"t = {self.t_s:.3f} s")
        self.t_s += T
        return Phi

    def sigma(self) -> np.ndarray:
        """(n,) standard deviations."""
        return np.sqrt(np.diag(self.P))
