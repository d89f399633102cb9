"""Calibration metrics of per-estimate sigmas: known answers for Gaussian errors, and what is left out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidarodom.evaluation.metrics import CALIBRATION_LEVELS, calibration_stats, motion_calibration
from lidarodom.evaluation.sigma_coverage import calibration_metrics, calibration_rows, plot_reliability


@pytest.fixture(scope="module")
def heteroscedastic():
    rng = np.random.default_rng(0)
    sigma = rng.uniform(0.2, 3.0, 40000)
    truth = rng.normal(size=sigma.size)
    return truth + sigma * rng.normal(size=sigma.size), sigma, truth


def test_calibrated_gaussian_errors_cover_68_and_95_percent(heteroscedastic):
    pred, sigma, truth = heteroscedastic
    s = calibration_stats(pred, sigma, truth)
    assert s["within_1sigma"] == pytest.approx(0.6827, abs=0.01)
    assert s["within_2sigma"] == pytest.approx(0.9545, abs=0.005)
    np.testing.assert_allclose(s["reliability"], CALIBRATION_LEVELS, atol=0.01)
    expected_nll = np.mean(np.log(sigma)) + 0.5 + 0.5 * math.log(2 * math.pi)  # E[z^2] = 1
    assert s["nll"] == pytest.approx(expected_nll, abs=0.02)
    assert s["sigma_error_corr"] > 0.4  # sigma rises where the error does


def test_overconfident_sigmas_cover_too_little_and_cost_likelihood(heteroscedastic):
    pred, sigma, truth = heteroscedastic
    good, bad = calibration_stats(pred, sigma, truth), calibration_stats(pred, 0.5 * sigma, truth)
    assert bad["within_1sigma"] == pytest.approx(0.3829, abs=0.01)  # P(|z| <= 0.5)
    assert bad["nll"] > good["nll"]


def test_a_constant_sigma_has_no_correlation_and_broken_sigmas_are_counted():
    pred, truth = np.array([1.0, 2.0, 0.0, 4.0]), np.zeros(4)
    s = calibration_stats(pred, np.ones(4), truth)
    assert math.isnan(s["sigma_error_corr"]) and s["within_1sigma"] == 0.5
    s = calibration_stats(pred, np.array([1.0, np.nan, -1.0, np.inf]), truth)
    assert s["n"] == 1 and s["n_invalid"] == 3


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="differ in length"):
        calibration_stats(np.zeros(3), np.ones(2), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        motion_calibration(np.zeros((3, 2)), np.ones((3, 1)), np.zeros((3, 2)))


def test_report_units_rows_and_the_reliability_plot(heteroscedastic):
    pred, sigma, truth = heteroscedastic
    n = 1000
    table = {"truth": np.stack([truth[:n], truth[:n]], 1), "sequence": np.array(["a"] * 600 + ["b"] * 400)}
    calibration = calibration_metrics(table, np.stack([pred[:n], pred[:n]], 1), np.stack([sigma[:n], sigma[:n]], 1))
    speed = calibration["overall"]["speed_kmh"]
    assert speed["mean_sigma"] == pytest.approx(3.6 * sigma[:n].mean())  # m/s -> km/h
    assert set(calibration["per_sequence"]) == {"a", "b"}
    rows = calibration_rows({"calibration": calibration})
    assert [r[0] for r in rows] == ["overall", "a", "b"] and rows[0][1] == str(n)
    assert calibration_rows({}) == []
    fig = plot_reliability(calibration)
    assert len(fig.axes[0].lines) == 3  # ideal, speed, yaw rate
