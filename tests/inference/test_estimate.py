"""The Estimate's quality and valid flag, and the one rule by which an invalid estimate's sigma is inflated."""

from __future__ import annotations

import dataclasses
import math

import pytest

from lidarodom.inference.estimate import VALID_QUALITY, Estimate, reported_quality
from lidarodom.inference.uncertainty import INVALID_VARIANCE_FACTOR, ModelSigma, inflated_sigma, output_sigma


def _estimate(**kwargs) -> Estimate:
    return Estimate(10.0, 0.1, 100.0, 0.002, 0.1, **kwargs)


def test_quality_is_the_last_field_so_positional_construction_still_holds():
    assert [f.name for f in dataclasses.fields(Estimate)][-1] == "quality"
    est = Estimate(10.0, 0.1, 100.0, 0.002, 0.1, 0.5, 0.01)  # the seven positional fields of before
    assert (est.speed_sigma, est.yaw_rate_sigma, est.quality) == (0.5, 0.01, None)
    assert Estimate(10.0, 0.1, 100.0, 0.002, 0.1, 0.5, 0.01, 0.7).quality == 0.7


@pytest.mark.parametrize(
    "quality, valid",
    [(None, True), (0.9, True), (1.0, True), (VALID_QUALITY, True), (0.2, False), (0.0, False), (0.4999, False)],
)
def test_valid_is_quality_at_least_the_threshold_or_unknown(quality, valid):
    assert VALID_QUALITY == 0.5
    assert _estimate(quality=quality).valid is valid


def test_a_nan_quality_is_not_valid_and_is_reported_as_unknown():
    est = _estimate(quality=float("nan"))
    assert est.valid is False and reported_quality(est) is None
    assert reported_quality(_estimate(quality=0.25)) == 0.25 and reported_quality(_estimate()) is None
    assert reported_quality(object()) is None  # anything without a quality: unknown


def test_inflated_sigma_multiplies_the_variances_by_the_factor_only_when_not_valid():
    assert inflated_sigma(0.5, 0.01, True) == (0.5, 0.01)
    s_v, s_w = inflated_sigma(0.5, 0.01, False)
    assert INVALID_VARIANCE_FACTOR == 1e4
    assert s_v**2 == pytest.approx(0.25 * INVALID_VARIANCE_FACTOR) and s_w**2 == pytest.approx(1e-4 * 1e4)
    assert (s_v, s_w) == pytest.approx((50.0, 1.0))  # sigma x 100


def test_output_sigma_applies_the_rule_to_the_estimates_own_sigma_or_the_fallback():
    fallback = ModelSigma(1.0, 0.05, "validation_rms")
    assert output_sigma(_estimate(quality=0.9), fallback) == (1.0, 0.05, "validation_rms")
    assert output_sigma(_estimate(), fallback) == (1.0, 0.05, "validation_rms")
    assert output_sigma(_estimate(quality=0.2), fallback) == pytest.approx((100.0, 5.0, "validation_rms"))
    own = _estimate(speed_sigma=0.5, yaw_rate_sigma=0.01, quality=0.2)
    assert output_sigma(own, fallback) == pytest.approx((50.0, 1.0, "model"))
    assert output_sigma(_estimate(quality=0.2), None) is None  # no sigma: nothing to inflate
    nan = output_sigma(_estimate(speed_sigma=float("nan"), yaw_rate_sigma=0.01, quality=0.2), None)
    assert math.isnan(nan[0])  # still not finite: a writer flags it as before
