"""Sigmas in SI from a sigma head's log outputs, the validation-fitted scale, and where they are read from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidarodom.inference.uncertainty import (
    LOG_SIGMA_RANGE,
    SIGMA_SCALE_KEYS,
    fit_sigma_scale,
    sigma_scale_from_metrics,
    sigma_to_si,
)


def test_sigma_to_si_known_answer():
    log_sigma = np.log([[0.5, 2.0]])
    got = sigma_to_si(log_sigma, [4.0, 0.1], [1.5, 1.0])
    np.testing.assert_allclose(got, [[0.5 * 4.0 * 1.5, 2.0 * 0.1]])


def test_sigma_to_si_clips_the_log_and_flags_what_is_not_finite():
    got = sigma_to_si(np.array([[100.0, np.nan], [-100.0, np.inf]]), [1.0, 1.0])
    assert got[0, 0] == pytest.approx(math.exp(LOG_SIGMA_RANGE[1]))
    assert got[1, 0] == pytest.approx(math.exp(LOG_SIGMA_RANGE[0]))
    assert np.isnan(got[0, 1]) and np.isnan(got[1, 1])  # never a finite-looking sigma from a broken output
    with pytest.raises(ValueError, match=r"\(B, 2\)"):
        sigma_to_si(np.zeros((3, 4)), [1.0, 1.0])


@pytest.mark.parametrize("method", ["coverage", "two_sigma", "nll"])
def test_the_fitted_scale_recovers_a_mis_scaled_gaussian_head(method):
    rng = np.random.default_rng(0)
    sigma = rng.uniform(0.5, 2.0, size=(50000, 2))
    errors = rng.normal(size=sigma.shape) * sigma * np.array([3.0, 0.5])  # the head is 3x over- / 2x under-confident
    np.testing.assert_allclose(fit_sigma_scale(errors, sigma, method=method), [3.0, 0.5], rtol=0.02)


def test_with_heavy_tails_the_coverage_scale_keeps_the_1sigma_band_at_68_percent():
    rng = np.random.default_rng(1)
    sigma = rng.uniform(0.5, 2.0, size=(50000, 2))
    errors = rng.standard_t(3, size=sigma.shape) * sigma  # Student t, 3 degrees of freedom
    within_1sigma, within_2sigma = {}, {}
    for method in ("coverage", "two_sigma", "nll"):
        scale = fit_sigma_scale(errors, sigma, method=method)
        within_1sigma[method] = np.mean(np.abs(errors) <= sigma * scale, axis=0)
        within_2sigma[method] = np.mean(np.abs(errors) <= 2 * sigma * scale, axis=0)
    assert np.all(np.abs(within_1sigma["coverage"] - 0.683) < 0.03)
    assert np.all(within_2sigma["coverage"] < 0.94)  # the tails: short of 95 % at 2 sigma
    np.testing.assert_allclose(within_2sigma["two_sigma"], 0.9545, atol=1e-3)  # exactly the 2-sigma share
    assert np.all(within_1sigma["two_sigma"] > 0.72)  # and more than 68 % within 1 sigma: the cautious side
    assert np.all(within_1sigma["nll"] > 0.8)  # the likelihood's scale: tails widen the band for everyone
    with pytest.raises(ValueError, match="coverage, two_sigma, nll"):
        fit_sigma_scale(errors, sigma, method="median")


def test_the_fitted_scale_ignores_broken_rows_and_defaults_to_one():
    errors = np.array([[1.0, np.nan], [2.0, 1.0]])
    sigma = np.array([[1.0, 1.0], [np.nan, 0.0]])
    np.testing.assert_allclose(fit_sigma_scale(errors, sigma, method="nll"), [1.0, 1.0])  # row 0 only; none
    assert fit_sigma_scale(errors, sigma)[1] == 1.0
    with pytest.raises(ValueError, match="both be"):
        fit_sigma_scale(np.zeros((3, 2)), np.zeros((2, 2)))


def test_the_scale_is_read_from_checkpoint_metrics():
    assert sigma_scale_from_metrics({SIGMA_SCALE_KEYS[0]: 2.0, SIGMA_SCALE_KEYS[1]: 0.5}) == (2.0, 0.5)
    assert sigma_scale_from_metrics(None) == (1.0, 1.0)
    assert sigma_scale_from_metrics({SIGMA_SCALE_KEYS[0]: -1.0, SIGMA_SCALE_KEYS[1]: 0.5}) == (1.0, 1.0)
