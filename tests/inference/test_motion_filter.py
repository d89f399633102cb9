"""The causal filter over the network's estimates: known answers, causality, restarts."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.inference.motion_filter import FilterConfig, MotionFilter, filter_estimates

DT = 0.1


def _drive(n: int) -> np.ndarray:
    return np.arange(n) * DT


def test_the_first_two_outputs_are_the_kalman_equations_by_hand():
    cfg = FilterConfig(speed_psd=2.0, yaw_rate_psd=0.5, initial_rate_std=(3.0, 1.0))
    z = np.array([[10.0, 0.1], [11.0, 0.3]])
    s = np.array([[0.5, 0.02], [0.4, 0.03]])
    out = filter_estimates(_drive(2), z, s, config=cfg)
    assert out[0] == pytest.approx(z[0])  # a start takes the first estimate as it is
    for k, (psd, rate_std) in enumerate(((2.0, 3.0), (0.5, 1.0))):
        # predicted variance of the value after DT: its own, the rate's spread, the process noise
        p00 = s[0, k] ** 2 + rate_std**2 * DT**2 + psd * DT**3 / 3
        gain = p00 / (p00 + s[1, k] ** 2)
        assert out[1, k] == pytest.approx(z[0, k] + gain * (z[1, k] - z[0, k]), rel=1e-12)


def test_noise_on_a_steady_drive_is_cut_and_a_ramp_is_followed_without_lag():
    rng = np.random.default_rng(0)
    n = 400
    t = _drive(n)
    truth = np.stack([8.0 + 0.5 * t, np.full(n, 0.05)], axis=1)  # accelerating at 0.5 m/s^2, steady turn
    sigma = np.tile([0.5, 0.03], (n, 1))
    noisy = truth + rng.normal(size=(n, 2)) * sigma
    out = filter_estimates(t, noisy, sigma, config=FilterConfig(speed_psd=0.1, yaw_rate_psd=0.001))
    raw_rms = np.sqrt(np.mean((noisy[50:] - truth[50:]) ** 2, axis=0))
    filtered_rms = np.sqrt(np.mean((out[50:] - truth[50:]) ** 2, axis=0))
    assert (filtered_rms < 0.6 * raw_rms).all()
    by_default = filter_estimates(t, noisy, sigma)  # tuned for yaw rates that change within a second
    assert (np.sqrt(np.mean((by_default[50:] - truth[50:]) ** 2, axis=0)) < raw_rms).all()
    clean = filter_estimates(t, truth, sigma)
    assert np.abs(clean[50:] - truth[50:]).max() < 1e-3  # a constant rate of change is followed exactly


def test_the_rates_are_the_state_s_rates_of_change_and_nan_before_a_start():
    motion_filter = MotionFilter()
    assert np.isnan(motion_filter.rates).all()
    t = _drive(200)
    for ti in t:  # speed ramps at 0.5 m/s^2, the yaw rate falls at 0.2 rad/s^2, no noise
        motion_filter.update(float(ti), [8.0 + 0.5 * ti, 0.3 - 0.2 * ti], [0.5, 0.03])
    np.testing.assert_allclose(motion_filter.rates, [0.5, -0.2], atol=1e-3)
    motion_filter.reset()
    assert np.isnan(motion_filter.rates).all()


def test_an_estimate_depends_only_on_those_before_it():
    rng = np.random.default_rng(1)
    t, z, s = _drive(60), rng.normal(size=(60, 2)), np.full((60, 2), 0.3)
    changed = z.copy()
    changed[30:] += 5.0
    a, b = filter_estimates(t, z, s), filter_estimates(t, changed, s)
    np.testing.assert_array_equal(a[:30], b[:30])
    assert not np.allclose(a[30:], b[30:])


def test_a_gap_restarts_from_the_next_estimate_and_a_missing_one_is_predicted_through():
    t = np.array([0.0, 0.1, 0.2, 2.0, 2.1])  # 1.8 s without an estimate: longer than max_gap_s
    z = np.array([[5.0, 0.0], [5.2, 0.0], [5.4, 0.0], [9.0, 0.2], [9.1, 0.2]])
    s = np.full((5, 2), 0.2)
    out = filter_estimates(t, z, s)
    assert out[3] == pytest.approx(z[3])
    z[2] = np.nan
    through = filter_estimates(t, z, s)
    assert np.isfinite(through[2]).all() and through[2, 0] > z[1, 0]  # the rising speed, carried on


def test_before_any_usable_estimate_there_is_none_and_bad_shapes_are_refused():
    f = MotionFilter()
    value, sigma = f.update(0.0, (np.nan, 0.0), (0.2, 0.01))
    assert np.isnan(value).all() and np.isnan(sigma).all()
    value, sigma = f.update(0.1, (3.0, 0.1), (0.2, 0.01))
    assert value == pytest.approx([3.0, 0.1]) and sigma == pytest.approx([0.2, 0.01])
    with pytest.raises(ValueError, match=r"estimates \(N, 2\)"):
        filter_estimates(_drive(3), np.zeros((3, 3)), np.ones((3, 3)))


def test_several_drives_are_filtered_each_on_its_own():
    from lidarodom.inference.motion_filter import filter_drives

    rng = np.random.default_rng(2)
    t = np.r_[_drive(20), _drive(20)]  # two drives, each from t = 0: interleaved below
    z, s = rng.normal(size=(40, 2)), np.full((40, 2), 0.3)
    drives = np.array(["a"] * 20 + ["b"] * 20)
    order = np.argsort(np.tile(np.arange(20), 2), kind="stable")  # a0 b0 a1 b1 ...
    out = filter_drives(drives[order], t[order], z[order], s[order])
    np.testing.assert_array_equal(out[drives[order] == "a"], filter_estimates(t[:20], z[:20], s[:20]))
    np.testing.assert_array_equal(out[drives[order] == "b"], filter_estimates(t[20:], z[20:], s[20:]))
