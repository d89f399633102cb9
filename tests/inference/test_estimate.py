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


def test_report_unit_properties_follow_the_field_names():
    est = Estimate(10.0, math.radians(5.0), 100.0, 0.002, 0.1, 0.5, math.radians(2.0))
    assert est.speed_kmh == pytest.approx(36.0) and est.yaw_rate_degs == pytest.approx(5.0)
    assert est.speed_kmh_sigma == pytest.approx(1.8) and est.yaw_rate_degs_sigma == pytest.approx(2.0)
    assert _estimate().speed_kmh_sigma is None and _estimate().yaw_rate_degs_sigma is None  # no sigma head


def test_the_old_yaw_rate_name_still_reads_with_a_deprecation_warning():
    est = _estimate()
    with pytest.warns(DeprecationWarning, match="yaw_rate_degs"):
        assert est.yaw_rate_dps == pytest.approx(est.yaw_rate_degs)


def test_field_names_are_quantity_unit_then_modifiers_and_old_names_upgrade():
    from lidarodom.inference.estimate import RENAMED_FIELDS, field_name, upgrade_field_names

    assert field_name("speed_kmh", "sigma") == "speed_kmh_sigma"
    assert field_name("yaw_rate_degs", "rms", "valid") == "yaw_rate_degs_rms_valid"
    with pytest.raises(ValueError, match="known: speed_kmh, yaw_rate_degs"):
        field_name("speed_mps")
    with pytest.raises(ValueError, match="modifier 'mean'"):
        field_name("speed_kmh", "mean")
    old = ["sequence", "speed_kmh", "yaw_rate_dps", "speed_sigma_kmh", "yaw_rate_sigma_degs", "yaw_rate_dps_filtered"]
    assert upgrade_field_names(old) == [
        "sequence",
        "speed_kmh",
        "yaw_rate_degs",
        "speed_kmh_sigma",
        "yaw_rate_degs_sigma",
        "yaw_rate_degs_filtered",
    ]
    assert upgrade_field_names({"speed_rms_kmh": 1.5, "n": 3}) == {"speed_kmh_rms": 1.5, "n": 3}
    assert upgrade_field_names({"yaw_rate_dps": 1.0, "yaw_rate_degs": 2.0}) == {"yaw_rate_degs": 2.0}  # today's wins
    assert not set(RENAMED_FIELDS) & set(RENAMED_FIELDS.values())  # never renamed onto an old name
