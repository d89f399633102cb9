"""The quality witness: column matching, the planar fit, the quality and the honest sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _shared import street_of_posts as _posts
from _shared import street_seen_after as _seen_after
from lidarodom.image import PAPER_SPEC, make_image
from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.quality import PairFlow, honest_sigma, image_flow, pair_quality


def _pair(seed: int, forward_m: float, yaw_rad: float, other: int | None = None) -> np.ndarray:
    world = _posts(seed)
    before = make_image(world, spec=PAPER_SPEC)
    after = make_image(_seen_after(world if other is None else _posts(other), forward_m, yaw_rad), spec=PAPER_SPEC)
    return np.stack([after, before])[None].astype(np.float32)  # (1, 2, H, W): channel 0 = t


@pytest.mark.parametrize(("forward_m", "yaw_deg"), [(0.8, 0.0), (1.5, 2.0), (0.3, -3.0)])
def test_the_witness_reads_a_known_motion(forward_m, yaw_deg):
    flow = image_flow(_pair(0, forward_m, math.radians(yaw_deg)), spec=PAPER_SPEC)
    assert flow.matched[0] > 50 and flow.residual[0] < 2.5  # columns
    assert flow.motion[0, 0] == pytest.approx(forward_m, abs=0.12 * forward_m + 0.05)
    assert math.degrees(flow.motion[0, 1]) == pytest.approx(yaw_deg, abs=0.6)


def test_an_unrelated_scan_is_no_motion_evidence():
    related = image_flow(_pair(0, 0.8, 0.0), spec=PAPER_SPEC)
    unrelated = image_flow(_pair(0, 0.8, 0.0, other=7), spec=PAPER_SPEC)
    assert unrelated.residual[0] > 3 * related.residual[0]
    est, sigma = np.array([[8.0, 0.0]]), np.array([[0.3, 0.01]])
    assert pair_quality(est, sigma, 0.1, unrelated)[0] < VALID_QUALITY <= pair_quality(est, sigma, 0.1, related)[0]


def test_quality_falls_and_sigma_grows_with_the_disagreement():
    flow = image_flow(_pair(0, 1.0, 0.0), spec=PAPER_SPEC)  # 10 m/s at 10 Hz
    sigma = np.array([[0.3, 0.01]])
    agree, disagree = np.array([[10.0, 0.0]]), np.array([[5.0, 0.0]])  # the network saturated at half
    assert pair_quality(agree, sigma, 0.1, flow)[0] > 0.7 > VALID_QUALITY > pair_quality(disagree, sigma, 0.1, flow)[0]
    widened = honest_sigma(disagree, sigma, 0.1, flow)
    assert widened[0, 0] > 4.0  # covers most of the 5 m/s the network is short
    assert np.all(honest_sigma(agree, sigma, 0.1, flow) >= sigma)


def test_the_period_reads_the_motion_per_scan():
    flow = image_flow(_pair(0, 1.0, 0.0), spec=PAPER_SPEC)  # 1 m per scan: 20 m/s at 20 Hz
    sigma = np.array([[0.3, 0.01]])
    assert pair_quality(np.array([[20.0, 0.0]]), sigma, 0.05, flow)[0] > 0.7
    assert pair_quality(np.array([[10.0, 0.0]]), sigma, 0.05, flow)[0] < VALID_QUALITY


def test_a_broken_sigma_stays_broken_and_no_witness_means_no_evidence():
    flow = PairFlow(
        motion=np.full((2, 2), np.nan),
        motion_se=np.full((2, 2), np.inf),
        matched=np.zeros(2, np.int64),
        out_of_range=np.zeros(2),
        residual=np.full(2, np.inf),
        inlier_share=np.zeros(2),
    )
    est, sigma = np.array([[5.0, 0.1], [5.0, 0.1]]), np.array([[np.nan, 0.01], [0.2, 0.01]])
    assert np.all(pair_quality(est, sigma, 0.1, flow) == 0.0)
    widened = honest_sigma(est, sigma, 0.1, flow)
    assert np.isnan(widened[0, 0]) and widened[1, 0] >= 0.2 * 10  # no evidence: widened the most


def test_image_flow_checks_its_input():
    with pytest.raises(ValueError, match="do not match the spec"):
        image_flow(np.zeros((1, 2, 8, 10), np.float32), spec=PAPER_SPEC)
    with pytest.raises(ValueError, match="max_shift"):
        image_flow(np.zeros((1, 2, 8, 300), np.float32), spec=PAPER_SPEC, max_shift=0)


def test_the_bundled_model_flags_an_unrelated_pair_and_widens_its_sigma():
    predictor = Predictor.from_checkpoint("default")
    pairs = np.concatenate([_pair(0, 0.8, 0.0), _pair(0, 0.8, 0.0, other=7)])
    est, sigma, quality = predictor.predict_batch(pairs, return_sigma=True, return_quality=True)
    predictor.honest_sigma = False
    _, own = predictor.predict_batch(pairs, return_sigma=True)
    assert quality[1] < VALID_QUALITY and np.all(sigma[1] > 3 * own[1])
    assert np.all(sigma >= own * (1 - 1e-9))


def test_the_compiled_median_is_numpys_median_of_the_finite_costs():
    from lidarodom.inference._match_kernel import finite_median

    rng = np.random.default_rng(0)
    scratch = np.empty(64)
    for n in (1, 2, 3, 8, 61):
        for _ in range(50):
            values = rng.normal(size=n)
            values[rng.random(n) < 0.2] = np.inf  # shifts that leave the sector
            finite = values[np.isfinite(values)]
            expected = np.median(finite) if len(finite) else np.nan
            assert finite_median(values, scratch) == pytest.approx(expected, nan_ok=True, abs=0)


def test_without_the_witness_there_is_no_quality_and_the_heads_own_sigma():
    predictor = Predictor.from_checkpoint("default")
    pairs = _pair(0, 0.8, 0.0, other=7)  # a pair the witness would flag
    predictor.honest_sigma = False
    _, own, _ = predictor.predict_batch(pairs, return_sigma=True, return_quality=True)
    predictor.witness = False
    _, sigma, quality = predictor.predict_batch(pairs, return_sigma=True, return_quality=True)
    assert np.isnan(quality).all() and np.array_equal(sigma, own)
    scans = [_posts(0), _seen_after(_posts(0), 0.8, 0.0)]
    estimate = predictor.predict_scans(scans, [0.0, 0.1])[1]
    assert estimate.quality is None and estimate.valid
