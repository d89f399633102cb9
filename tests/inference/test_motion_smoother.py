"""The offline smoother over the network's estimates: known answers, the lead, segments, drives."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from lidarodom.inference.motion_filter import FilterConfig, filter_estimates
from lidarodom.inference.motion_smoother import SmootherConfig, smooth_drives, smooth_estimates

DT = 0.1
DIFFUSE = (1e3, 1e3)  # a rate prior too wide to pull: a noise-free ramp is then followed exactly


def _drive(n: int) -> np.ndarray:
    return np.arange(n) * DT


def _rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def test_two_estimates_meet_where_the_kalman_smoother_by_hand_puts_them():
    cfg = SmootherConfig(speed_psd=2.0, yaw_rate_psd=0.5, initial_rate_std=(3.0, 1.0), lead_periods=0.0)
    z = np.array([[10.0, 0.1], [11.0, 0.3]])
    s = np.array([[0.5, 0.02], [0.4, 0.03]])
    out = smooth_estimates(_drive(2), z, s, config=cfg)
    filtered = filter_estimates(_drive(2), z, s, config=FilterConfig(speed_psd=2.0, yaw_rate_psd=0.5))
    assert out[1] == pytest.approx(filtered[1], rel=1e-12)  # the last row has no later scan: the filter's value
    for k, (psd, rate_std) in enumerate(((2.0, 3.0), (0.5, 1.0))):
        # the first value, smoothed: the two estimates weighed by their variances, the second one's
        # spread by the rate's prior and the process noise over DT (value and rate start independent)
        far = s[1, k] ** 2 + rate_std**2 * DT**2 + psd * DT**3 / 3
        expected = (z[0, k] / s[0, k] ** 2 + z[1, k] / far) / (1 / s[0, k] ** 2 + 1 / far)
        assert out[0, k] == pytest.approx(expected, rel=1e-9)


def test_noise_is_cut_more_than_by_the_causal_filter_and_a_ramp_is_followed_exactly():
    rng = np.random.default_rng(0)
    n = 400
    t = _drive(n)
    truth = np.stack([8.0 + 0.5 * t, 0.2 * np.sin(t)], axis=1)  # accelerating, weaving
    sigma = np.tile([0.5, 0.03], (n, 1))
    noisy = truth + rng.normal(size=(n, 2)) * sigma
    cfg = SmootherConfig(lead_periods=0.0, initial_rate_std=DIFFUSE)
    smoothed = smooth_estimates(t, noisy, sigma, config=cfg)
    causal = filter_estimates(t, noisy, sigma)
    inner = slice(20, -20)  # away from the ends, where the smoother has scans on both sides
    assert (_rms(smoothed[inner], truth[inner]) < 0.8 * _rms(causal[inner], truth[inner])).all()
    ramp = np.stack([8.0 + 0.5 * t, 0.3 - 0.2 * t], axis=1)
    np.testing.assert_allclose(smooth_estimates(t, ramp, sigma, config=cfg), ramp, atol=1e-6)


def test_the_lead_reads_each_value_that_fraction_of_a_period_later_and_undoes_a_lag():
    n = 300
    t = _drive(n)
    ramp = np.stack([8.0 + 0.5 * t, 0.3 - 0.2 * t], axis=1)
    sigma = np.tile([0.5, 0.03], (n, 1))
    led = smooth_estimates(t, ramp, sigma, config=SmootherConfig(lead_periods=0.4, initial_rate_std=DIFFUSE))
    np.testing.assert_allclose(led, ramp + 0.4 * DT * np.array([0.5, -0.2]), atol=1e-6)
    # estimates that trail a weaving yaw rate by 40 ms: a lead of 0.4 periods takes most of that back
    truth = 0.3 * np.sin(2.0 * t)
    late = np.stack([np.full(n, 8.0), 0.3 * np.sin(2.0 * (t - 0.04))], axis=1)
    none, lead = (smooth_estimates(t, late, sigma, config=SmootherConfig(lead_periods=p))[:, 1] for p in (0.0, 0.4))
    assert _rms(lead[20:-20], truth[20:-20]) < 0.3 * _rms(none[20:-20], truth[20:-20])


def test_each_value_uses_the_scans_after_it_within_its_segment_only():
    rng = np.random.default_rng(1)
    t = np.concatenate([_drive(30), 10.0 + _drive(30)])  # a 7 s gap: two segments
    z, s = rng.normal(size=(60, 2)), np.full((60, 2), 0.3)
    base = smooth_estimates(t, z, s)
    changed = z.copy()
    changed[20] += 5.0
    out = smooth_estimates(t, changed, s)
    assert not np.allclose(out[15:20], base[15:20])  # later scans reach back: not causal
    np.testing.assert_array_equal(out[30:], base[30:])  # the next segment starts afresh
    np.testing.assert_array_equal(out[30:], smooth_estimates(t[30:], z[30:], s[30:]))


def test_a_missing_estimate_is_smoothed_through_and_rows_before_a_start_are_nan():
    n = 40
    t = _drive(n)
    ramp = np.stack([8.0 + 0.5 * t, np.full(n, 0.1)], axis=1)
    s = np.full((n, 2), 0.3)
    z = ramp.copy()
    z[:3, 0] = np.nan  # no speed at first: the segment starts at row 3
    z[20] = np.nan
    s[25, 1] = 0.0  # a zero sigma is not usable either
    out = smooth_estimates(t, z, s, config=SmootherConfig(lead_periods=0.0, initial_rate_std=DIFFUSE))
    assert np.isnan(out[:3]).all()
    np.testing.assert_allclose(out[3:], ramp[3:], atol=1e-6)  # rows 20 and 25 filled from their neighbours


def test_drives_are_smoothed_each_on_its_own_and_bad_input_is_refused():
    rng = np.random.default_rng(2)
    t = np.concatenate([_drive(20), _drive(20)])
    z, s = rng.normal(size=(40, 2)), np.full((40, 2), 0.3)
    drives = np.array(["a"] * 20 + ["b"] * 20)
    out = smooth_drives(drives, t, z, s)
    np.testing.assert_array_equal(out[20:], smooth_estimates(t[20:], z[20:], s[20:]))
    with pytest.raises(ValueError, match="need t"):
        smooth_estimates(t[:5], z, s)
    with pytest.raises(ValidationError):
        SmootherConfig(lead_periods=1.5)
    with pytest.raises(ValidationError):
        SmootherConfig(smoothing=True)


def test_a_fixed_lag_uses_that_many_later_scans_and_a_long_one_is_the_whole_segment():
    rng = np.random.default_rng(3)
    t, z, s = _drive(50), rng.normal(size=(50, 2)), np.full((50, 2), 0.3)
    one = SmootherConfig(max_lag_scans=1)
    base = smooth_estimates(t, z, s, config=one)
    changed = z.copy()
    changed[30] += 5.0
    out = smooth_estimates(t, changed, s, config=one)
    np.testing.assert_array_equal(out[:29], base[:29])  # row 30 reaches back one scan, no further
    assert not np.allclose(out[29], base[29])
    short = slice(0, 15)  # a lag longer than the segment: every later scan, the whole-segment values
    np.testing.assert_allclose(
        smooth_estimates(t[short], z[short], s[short], config=SmootherConfig(max_lag_scans=20)),
        smooth_estimates(t[short], z[short], s[short]),
        atol=1e-12,
    )


@pytest.mark.parametrize("lag", [1, 3])
def test_the_streaming_smoother_gives_the_offline_fixed_lag_values_lag_scans_late(lag):
    from lidarodom.inference.motion_smoother import FixedLagSmoother

    rng = np.random.default_rng(4)
    t = _drive(120) + rng.uniform(-0.002, 0.002, 120)  # jittered stamps
    t[40:] += 0.1  # a lost scan: one step of 0.2 s
    t[60:] += 10.0  # a gap: a new segment
    t[80] = t[79]  # a duplicate stamp: another
    t[100:] -= 0.35  # time going back: another
    z, s = rng.normal(size=(120, 2)), np.full((120, 2), 0.3)
    z[15] = np.nan  # smoothed through, in both forms
    z[60, 1] = np.nan  # an unusable start: the segment starts one row later
    offline = smooth_estimates(t, z, s, config=SmootherConfig(max_lag_scans=lag))
    smoother = FixedLagSmoother(lag)
    out = [smoother.update(float(ti), zi, si) for ti, zi, si in zip(t, z, s)]
    starts = {0, 61, 80, 100}
    emitted = 0
    for i, item in enumerate(out):
        first = max(k for k in starts if k <= i)
        if i - first < lag or i == 60:
            assert item is None, i  # nothing yet: the segment has not run lag scans
            continue
        stamp, value = item
        assert stamp == t[i - lag]
        np.testing.assert_allclose(value, offline[i - lag], atol=1e-12)
        emitted += 1
    assert emitted == 120 - 1 - 4 * lag
    for bad in (0, 21, 2.5):
        with pytest.raises(ValueError, match="whole number from 1 to 20"):
            FixedLagSmoother(bad)
