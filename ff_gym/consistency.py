"""A filter's consistency: normalized errors and the chi-square bounds of their averages.

`normalized_error` is e^T P^-1 e: the NEES of a state error e with the filter's error
covariance P, or the NIS of an innovation with its covariance S. Where the filter is
consistent (its errors zero-mean Gaussian of the covariance it reports), each is a
chi-square value of n degrees of freedom (n = the length of e), and the mean of m
independent ones is distributed as chi2(m n) / m: `average_bounds` gives that mean's
two-sided interval.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2


def normalized_error(error: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """e^T P^-1 e of errors `error` (..., n) with covariances `covariance` (..., n, n):
    an array of shape (...) (a 0-d array for one error)."""
    error = np.asarray(error, dtype=float)
    solved = np.linalg.solve(np.asarray(covariance, dtype=float), error[..., None])[..., 0]
    return np.einsum("...i,...i->...", error, solved)


def average_bounds(
    dimension: int, count: int | np.ndarray, probability: float = 0.95
) -> tuple[np.ndarray, np.ndarray]:
    """The two-sided `probability` interval (low, high) of the mean of `count` independent
    chi-square values of `dimension` degrees of freedom: chi2.ppf((1 -+ probability) / 2,
    count * dimension) / count (arrays where `count` is one)."""
    if dimension < 1 or not 0.0 < probability < 1.0 or np.any(np.asarray(count) < 1):
        raise ValueError(
            f"average_bounds needs dimension >= 1, count >= 1 and 0 < probability < 1, got "
            f"{dimension!r}, {count!r}, {probability!r}"
        )
    count = np.asarray(count, dtype=float)
    tail = (1.0 - probability) / 2.0
    low, high = chi2.ppf([[tail], [1.0 - tail]], count.ravel() * dimension) / count.ravel()
    return low.reshape(count.shape), high.reshape(count.shape)
