"""Error statistics on known answers, and the unit conversions of reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidarodom.evaluation.metrics import error_stats, motion_metrics, to_report_units
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS


def test_error_stats_known_answer():
    truth = np.zeros(4)
    pred = np.array([1.0, -1.0, 3.0, -3.0])
    s = error_stats(pred, truth)
    assert s["rms"] == pytest.approx(math.sqrt(5.0))
    assert s["mae"] == pytest.approx(2.0)
    assert s["bias"] == pytest.approx(0.0)
    assert s["max"] == pytest.approx(3.0)
    assert s["p95"] == pytest.approx(np.percentile([1, 1, 3, 3], 95))
    assert s["n"] == 4


def test_bias_has_the_sign_of_prediction_minus_truth():
    assert error_stats(np.array([2.0, 2.0]), np.array([1.0, 1.0]))["bias"] == pytest.approx(1.0)


def test_empty_and_mismatched():
    assert math.isnan(error_stats(np.zeros(0), np.zeros(0))["rms"])
    with pytest.raises(ValueError):
        error_stats(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError):
        motion_metrics(np.zeros((3, 3)), np.zeros((3, 3)))


def test_report_units():
    pred = np.array([[1.0, 0.1], [3.0, -0.1]])
    truth = np.array([[2.0, 0.0], [2.0, 0.0]])
    rep = to_report_units(motion_metrics(pred, truth))
    assert rep["speed_kmh"]["rms"] == pytest.approx(3.6)
    assert rep["yaw_rate_degs"]["rms"] == pytest.approx(0.1 * RADS_TO_DEGS)
    assert rep["speed_kmh"]["n"] == 2
    assert pytest.approx(36.0) == MPS_TO_KMH * 10
