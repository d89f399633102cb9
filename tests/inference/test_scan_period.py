"""The running scan period of a live recording: any rate, jitter passes, a lost scan resets."""

from __future__ import annotations

import pytest

from lidarodom.inference.scan_period import ScanPeriod


@pytest.mark.parametrize("hz", [5.0, 10.0, 20.0])
def test_the_period_follows_the_rate_and_a_lost_scan_is_a_gap(hz):
    period = ScanPeriod()
    steps = [1 / hz * f for f in (1.0, 1.002, 0.998, 1.001)]
    assert [period.observe(dt) for dt in steps][-1] == pytest.approx(1 / hz, rel=3e-3)
    assert period.observe(2 / hz) is None  # one revolution lost: not one scan's motion
    assert period.observe(1 / hz) == pytest.approx(1 / hz, rel=3e-3)


def test_the_first_step_may_be_as_slow_as_5_hz_and_steps_back_are_refused():
    assert ScanPeriod().observe(0.2) == pytest.approx(0.2)
    assert ScanPeriod().observe(0.35) is None
    assert ScanPeriod().observe(-0.1) is None and ScanPeriod().observe(0.0) is None


def test_a_fixed_gap_overrides_the_rule_and_reset_forgets():
    period = ScanPeriod(max_gap_s=0.15)
    assert period.observe(0.2) is None and period.observe(0.1) == pytest.approx(0.1)
    period.reset()
    assert period.period is None
    with pytest.raises(ValueError, match="max_gap_s"):
        ScanPeriod(max_gap_s=0.0)
