"""The sigma factors fitted on held-out teacher residuals, the teacher's own noise accounted for.

Against a teacher, an error is the student's plus the teacher's: with independent errors
``var(student - teacher) = (s * sigma)^2 + sigma_teacher^2``.  Fitting ``s`` to the raw
residuals would charge the student with the teacher's noise; here ``s`` is the factor
whose intervals ``2 * sqrt((s * sigma)^2 + sigma_teacher^2)`` hold the Gaussian 2-sigma
share (95.45 %) of the held-out residuals: the split-conformal rule the trainer and
``lidarodom calibrate`` use (``two_sigma``), with the teacher's variance added in.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_SCALE_FRACTION", "fit_scale_with_noise", "within_sigma"]

_TWO_SIGMA_SHARE = 0.9545
#: The factor is never below this fraction of the one fitted without the teacher's noise: where the
#: teacher's noise alone seems to explain the residuals, the student's own errors are not known to be
#: zero, only smaller than the teacher can tell.
MIN_SCALE_FRACTION = 0.25


def _share_within(s: float, z: np.ndarray, sigma: np.ndarray, noise: np.ndarray, k: float) -> float:
    return float(np.mean(np.abs(z) <= k * np.sqrt((s * sigma) ** 2 + noise**2)))


def _fit_one(errors: np.ndarray, sigma: np.ndarray, noise: np.ndarray) -> float:
    plain = float(np.quantile(np.abs(errors) / sigma, _TWO_SIGMA_SHARE) / 2.0)
    if not np.any(noise > 0):
        return plain  # the trainer's two_sigma factor exactly
    lo, hi = MIN_SCALE_FRACTION * plain, max(plain, 1e-9) * 4.0
    if _share_within(lo, errors, sigma, noise, 2.0) >= _TWO_SIGMA_SHARE:
        return lo
    for _ in range(60):  # the share grows with s: bisection on log s
        mid = float(np.sqrt(lo * hi))
        if _share_within(mid, errors, sigma, noise, 2.0) >= _TWO_SIGMA_SHARE:
            hi = mid
        else:
            lo = mid
    return hi


def fit_scale_with_noise(errors: np.ndarray, sigma: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """(2,) factors for the head's sigmas (N, 2), given residuals against a teacher (N, 2) of noise (N, 2).

    Rows with a non-finite value or a sigma <= 0 are left out; without any, the factor is 1.
    """
    e, s, n = (np.asarray(a, np.float64) for a in (errors, sigma, noise))
    if not (e.shape == s.shape == n.shape) or e.ndim != 2 or e.shape[1] != 2:
        raise ValueError(f"errors {e.shape}, sigmas {s.shape} and noise {n.shape} must all be (N, 2)")
    scale = np.ones(2)
    for k in range(2):
        ok = np.isfinite(e[:, k]) & np.isfinite(s[:, k]) & np.isfinite(n[:, k]) & (s[:, k] > 0)
        if ok.any():
            scale[k] = _fit_one(e[ok, k], s[ok, k], np.abs(n[ok, k]))
    return scale


def within_sigma(errors: np.ndarray, sigma: np.ndarray, noise: np.ndarray, *, k: float) -> np.ndarray:
    """(2,) share of residuals within ``k`` of the combined sigma sqrt(sigma^2 + noise^2), per output."""
    e, s, n = (np.asarray(a, np.float64) for a in (errors, sigma, noise))
    combined = np.sqrt(s**2 + n**2)
    ok = np.isfinite(e) & np.isfinite(combined)
    return np.array([np.mean(np.abs(e[ok[:, j], j]) <= k * combined[ok[:, j], j]) for j in range(2)])
