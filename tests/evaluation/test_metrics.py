"""Error statistics on known answers, and the unit conversions of reports."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lidarodom.evaluation.metrics import drive_rows, error_stats, estimate_lag, motion_metrics, to_report_units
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


def _turning_drive(n: int = 400, period: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """A drive's times and (speed, yaw rate) truth: slow waves, as in town driving."""
    t = np.arange(n) * period
    truth = np.stack([8.0 + 2.0 * np.sin(0.3 * t), 0.3 * np.sin(0.7 * t) + 0.1 * np.sin(1.9 * t)], axis=1)
    return t, truth


def test_the_lag_of_a_delayed_estimate_is_its_delay():
    t, truth = _turning_drive()
    late = np.stack([np.interp(t - 0.04, t, truth[:, k]) for k in range(2)], axis=1)  # 40 ms late
    lag = estimate_lag(np.zeros(len(t)), t, late, truth)
    for key in ("speed", "yaw_rate"):
        assert lag[key]["lag_s"] == pytest.approx(0.04)
        assert lag[key]["rms_at_lag"] < 0.02 * lag[key]["rms"]
        assert lag[key]["n"] == len(t) - 4  # 0.2 s kept clear at each end of the drive


def test_previous_ground_truth_lags_by_one_scan_period_and_drives_stay_apart():
    t, truth = _turning_drive()
    previous = np.vstack([truth[:1], truth[:-1]])
    # two drives on the same clock: shifting one must never read the other's truth
    drives = np.repeat(["a", "b"], len(t))
    t2, truth2, previous2 = np.tile(t, 2), np.vstack([truth, -truth]), np.vstack([previous, -previous])
    lag = estimate_lag(drives, t2, previous2, truth2)
    assert lag["yaw_rate"]["lag_s"] == pytest.approx(0.1) and lag["speed"]["lag_s"] == pytest.approx(0.1)
    assert lag["yaw_rate"]["rms_at_lag"] < 1e-12


def test_estimate_lag_checks_its_input():
    t, truth = _turning_drive(10)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        estimate_lag(np.zeros(10), t, truth[:, 0], truth)
    with pytest.raises(ValueError, match="max_lag_s"):
        estimate_lag(np.zeros(10), t, truth, truth, max_lag_s=0.0)
    short = estimate_lag(np.zeros(3), t[:3], truth[:3], truth[:3])  # no row 0.2 s clear of both ends
    assert short["speed"]["n"] == 0 and math.isnan(short["speed"]["lag_s"])


def test_drive_rows_groups_each_drive_in_time_order_and_drops_the_short_ones():
    drives = np.array(["b", "a", "b", "c", "a", "b"])
    t = np.array([2.0, 1.0, 0.5, 9.0, 0.0, 1.0])
    assert [r.tolist() for r in drive_rows(drives, t)] == [[2, 5, 0], [4, 1]]  # "c" has one row
    assert [r.tolist() for r in drive_rows(drives, t, min_rows=1)] == [[2, 5, 0], [4, 1], [3]]
