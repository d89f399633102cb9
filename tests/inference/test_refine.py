"""Coarse to fine: the warp, the refinement's loop, and the bundled model beyond its reach."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import lidarodom.inference.refine as refine_module
from _shared import street_of_posts as _posts
from _shared import street_seen_after as _seen_after
from lidarodom.geometry import warp_planar
from lidarodom.image import PAPER_SPEC, make_image
from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.finite import NonFiniteEstimateError
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.refine import REFUSED_QUALITY, RefineConfig, refine_estimates, refine_motion
from lidarodom.inference.uncertainty import ModelSigma


def test_the_warp_moves_static_points_back_and_turns_them_against_the_turn():
    p = np.array([[10.0, 0.0, 1.0], [0.0, 5.0, -1.0]])
    np.testing.assert_allclose(warp_planar(p, distance=1.0, yaw=0.0), [[9.0, 0.0, 1.0], [-1.0, 5.0, -1.0]])
    # a quarter turn left along an arc of chord sqrt(2): the sensor ends at (1, 1) facing +y
    q = warp_planar(np.array([[1.0, 2.0, 0.0]]), distance=np.sqrt(2.0), yaw=np.pi / 2)
    np.testing.assert_allclose(q, [[1.0, 0.0, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="points must be"):
        warp_planar(np.zeros((3, 2)), distance=1.0, yaw=0.0)


def test_the_warp_is_what_the_sensor_sees_after_the_move():
    world = _posts(0)
    np.testing.assert_allclose(warp_planar(world, distance=2.0, yaw=0.0), _seen_after(world, 2.0, 0.0), atol=1e-9)


@pytest.fixture
def hypothesis_images(monkeypatch):
    """The warped image of scan t-1 becomes a constant image holding its hypothesis (m per scan) / 10."""

    def image_of(points, motion, *, spec):
        return np.full(spec.shape, motion[0] / 10.0, np.float32)

    monkeypatch.setattr(refine_module, "warped_image", image_of)


def _reader(true_m: float, *, reach_m: float = 1.5, prior_m: float | None = None):
    """A network that reads the left-over ``true_m - h`` up to ``reach_m`` (or always ``prior_m``)."""

    def network(pairs):
        h = pairs[:, 1].mean(axis=(1, 2)).astype(np.float64) * 10.0
        left = np.full_like(h, prior_m) if prior_m is not None else np.minimum(true_m - h, reach_m)
        return np.stack([left, np.zeros_like(left)], axis=1), np.full((len(h), 2), 0.05)

    return network


def _refine(network, start_m: float, config: RefineConfig | None = None):
    images = np.zeros((1, *PAPER_SPEC.shape), np.float32)
    config = config or RefineConfig(min_matched=0)
    return refine_motion(
        network, images, [np.zeros((1, 3))], np.array([[start_m, 0.0]]), spec=PAPER_SPEC, config=config
    )


@pytest.mark.parametrize("true_m", [2.0, 3.0, 5.5])
def test_a_reading_that_follows_the_warp_converges_to_the_motion(hypothesis_images, true_m):
    found = _refine(_reader(true_m), start_m=1.4)
    assert found.accepted[0]
    assert found.motion[0, 0] == pytest.approx(true_m, abs=0.1)
    assert 1 <= found.steps[0] <= RefineConfig().max_steps
    np.testing.assert_allclose(found.sigma, 0.05)


def test_a_reading_that_ignores_the_warp_is_refused(hypothesis_images):
    found = _refine(_reader(0.0, prior_m=0.7), start_m=1.5)  # open road: the same reading whatever the warp
    assert not found.accepted[0] and found.steps[0] == RefineConfig().max_steps  # it climbs, never agrees
    assert found.spread[0, 0] == pytest.approx(RefineConfig().lead_far_m - RefineConfig().lead_near_m)


def test_refinement_stops_after_max_steps_unaccepted_when_still_moving(hypothesis_images):
    found = _refine(_reader(9.0, reach_m=1.1), start_m=1.3, config=RefineConfig(min_matched=0, max_steps=2))
    assert found.steps[0] == 2 and not found.accepted[0]
    assert 1.3 < found.motion[0, 0] < 9.0


def _fake_predictor(network):
    return SimpleNamespace(network_per_scan=network, spec=PAPER_SPEC, witness=False, honest_sigma=False)


def test_only_estimates_beyond_start_with_scans_are_refined_and_a_refusal_is_flagged(hypothesis_images):
    pairs = np.zeros((3, 2, *PAPER_SPEC.shape), np.float32)
    plain = (np.array([[5.0, 0.0], [17.0, 0.0], [18.0, 0.0]]), np.full((3, 2), 0.3), np.full(3, 0.9))
    config = RefineConfig(min_matched=0)
    points = [np.zeros((1, 3)), np.zeros((1, 3)), None]  # 0.5 m a scan; 1.7 m a scan; no scan t-1
    est, sigma, quality, steps, accepted = refine_estimates(
        _fake_predictor(_reader(0.0, prior_m=0.7)), pairs, points, plain, 0.1, config
    )
    assert list(steps) == [0, config.max_steps, 0] and not accepted.any()
    np.testing.assert_array_equal(est, plain[0])  # a refusal keeps the plain estimate...
    assert quality[1] == REFUSED_QUALITY < VALID_QUALITY and quality[0] == quality[2] == 0.9  # ...flagged
    assert sigma[1, 0] > 10 * plain[1][1, 0] and np.all(sigma[[0, 2]] == 0.3)  # by the spread (6 m/s)
    est, sigma, _, _, accepted = refine_estimates(_fake_predictor(_reader(2.5)), pairs, points, plain, 0.1, config)
    assert accepted[1] and est[1, 0] == pytest.approx(25.0, abs=1.0)  # 2.5 m a scan at 10 Hz
    off = refine_estimates(_fake_predictor(_reader(2.5)), pairs, points, plain, 0.1, RefineConfig(enabled=False))
    np.testing.assert_array_equal(off[0], plain[0])


@pytest.fixture(scope="module")
def bundled():
    predictor = Predictor.from_checkpoint("default")
    predictor.register = None  # the coarse-to-fine stage alone (registration: test_register.py)
    return predictor


def _stream(predictor: Predictor, world: np.ndarray, forward_m: float, *, refine: bool):
    predictor.refine = RefineConfig(enabled=refine)
    predictor.reset()
    predictor.update(world.astype(np.float32), 0.0)
    return predictor.update(_seen_after(world, forward_m, 0.0).astype(np.float32), 0.1)


@pytest.mark.parametrize("seed", [0, 3])
def test_the_bundled_model_reads_2_5_m_a_scan_once_refined(bundled, seed):
    world = _posts(seed)
    plain, refined = _stream(bundled, world, 2.5, refine=False), _stream(bundled, world, 2.5, refine=True)
    assert plain.speed * 0.1 < 2.1  # beyond its reach the network reads low...
    assert refined.speed * 0.1 == pytest.approx(2.5, abs=0.15)  # ...and the warped pairs read the rest
    assert refined.valid and refined.speed_sigma * 0.1 < 0.2


def test_within_reach_the_refinement_changes_nothing(bundled):
    world = _posts(0)
    plain, refined = _stream(bundled, world, 0.8, refine=False), _stream(bundled, world, 0.8, refine=True)
    assert (refined.speed, refined.yaw_rate, refined.speed_sigma) == (plain.speed, plain.yaw_rate, plain.speed_sigma)


@pytest.mark.slow
def test_a_5_hz_town_drive_is_read_at_50_km_h_once_refined(bundled):
    """The envelope preset's town at 5 Hz: 2 m and more a scan, beyond the plain network's reach."""
    from lidarodom.sim import Simulation, make_preset

    cfg = make_preset("envelope", seed=5)
    town = next(d for d in cfg.drives if d.road is None and d.areas == "A")
    drive = town.model_copy(update={"n_frames": 70, "rotation_hz": 5.0, "mount": None, "lidar": None})
    frames = list(Simulation(cfg.model_copy(update={"drives": [drive]})).iter_frames())[30:]
    truth = np.array([0.5 * (a.speed + b.speed) for a, b in zip(frames, frames[1:])])
    assert truth.max() * 3.6 > 36.0  # beyond 2 m a scan
    rms = {}
    for refine in (False, True):
        bundled.refine = RefineConfig(enabled=refine)
        est = bundled.predict_scans([f.points for f in frames], [f.time_s for f in frames])[1:]
        rms[refine] = float(np.sqrt(np.mean((np.array([e.speed for e in est]) - truth) ** 2)) * 3.6)
    assert rms[True] <= 4.0 and rms[True] < 0.6 * rms[False], rms  # 6.8 -> 3.5 km/h here


def test_every_command_refines_by_default_and_can_turn_it_off():
    from lidarodom.evaluation.options import EvaluateOptions
    from lidarodom.inference.predict_options import PredictOptions
    from lidarodom.inference.prediction_outputs import load_predictor
    from lidarodom.live.session import LiveConfig
    from lidarodom.ros2.config import Ros2Config
    from lidarodom.ros2.process import load_predictor as ros2_predictor

    assert EvaluateOptions().refine and PredictOptions().refine and Ros2Config().refine
    assert LiveConfig(model=Path("default")).refine
    on, off = load_predictor("default"), load_predictor("default", refine=False)
    assert on.refine.enabled and on.register.enabled and not (off.refine.enabled or off.register.enabled)
    predictor, _ = ros2_predictor(Ros2Config(refine=False))
    assert not (predictor.refine.enabled or predictor.register.enabled)


def test_the_int8_graph_reads_past_1_5_m_and_refines():
    """Calibrated on pairs up to 3 m a scan: an int8 graph calibrated to 1.5 m clipped every reading there."""
    predictor = Predictor.from_checkpoint("default", backend="onnx-int8", threads=1)
    world = _posts(0)
    plain, refined = _stream(predictor, world, 2.5, refine=False), _stream(predictor, world, 2.5, refine=True)
    assert plain.speed * 0.1 > 1.6
    assert refined.speed * 0.1 == pytest.approx(2.5, abs=0.15) and refined.valid


def test_without_a_sigma_head_an_accepted_refinement_gets_the_witness_quality(bundled):
    world = _posts(0)
    pair = np.stack([make_image(_seen_after(world, 2.5, 0.0), spec=PAPER_SPEC), make_image(world, spec=PAPER_SPEC)])
    no_head = SimpleNamespace(
        network_per_scan=lambda pairs: (bundled.network_per_scan(pairs)[0], None),
        spec=PAPER_SPEC,
        witness=True,
        honest_sigma=True,
        model_sigma=ModelSigma(1.0, 0.02, "validation_rms"),
    )
    plain = (np.array([[17.8, 0.0]]), None, np.array([0.2]))
    est, sigma, quality, _, accepted = refine_estimates(no_head, pair[None], [world], plain, 0.1, RefineConfig())
    assert accepted[0] and sigma is None
    assert est[0, 0] * 0.1 == pytest.approx(2.5, abs=0.15) and quality[0] >= VALID_QUALITY


def test_turning_refinement_off_between_scans_is_allowed(bundled):
    world = _posts(0)
    bundled.refine = RefineConfig()
    bundled.reset()
    bundled.update(world.astype(np.float32), 0.0)
    bundled.refine = None
    estimate = bundled.update(_seen_after(world, 2.5, 0.0).astype(np.float32), 0.1)
    assert estimate.speed * 0.1 < 2.1  # the plain reading


def test_a_non_finite_reading_of_a_warped_pair_is_refused_loudly(bundled, monkeypatch):
    world = _posts(0)
    bundled.refine = RefineConfig()
    bundled.reset()
    bundled.update(world.astype(np.float32), 0.0)
    run = bundled._run
    calls = []

    def broken(x):
        calls.append(len(x))
        out = np.array(run(x), np.float64)
        return out if len(calls) == 1 else np.full_like(out, np.nan)  # the plain pass is fine

    monkeypatch.setattr(bundled, "_run", broken)
    with pytest.raises(NonFiniteEstimateError, match="warped pair 0 of a refinement"):
        bundled.update(_seen_after(world, 2.5, 0.0).astype(np.float32), 0.1)


def test_a_flagged_estimate_below_start_is_refined_only_when_asked(hypothesis_images):
    pairs = np.zeros((2, 2, *PAPER_SPEC.shape), np.float32)
    plain = (np.array([[12.0, 0.0], [12.0, 0.0]]), np.full((2, 2), 0.3), np.array([0.2, 0.9]))  # 1.2 m a scan
    points = [np.zeros((1, 3)), np.zeros((1, 3))]
    network = _fake_predictor(_reader(2.0))
    _, _, _, steps, _ = refine_estimates(network, pairs, points, plain, 0.1, RefineConfig(min_matched=0))
    assert not steps.any()  # under start_m = 1.5
    asked = RefineConfig(min_matched=0, start_invalid_m=1.0)
    est, _, _, steps, accepted = refine_estimates(network, pairs, points, plain, 0.1, asked)
    assert steps[0] > 0 and accepted[0] and est[0, 0] == pytest.approx(20.0, abs=1.0)  # the flagged one
    assert steps[1] == 0  # the valid one stays plain


def test_the_far_lead_must_be_beyond_the_near_one():
    with pytest.raises(ValueError, match="lead_far_m"):
        RefineConfig(lead_near_m=1.0, lead_far_m=0.4)
    with pytest.raises(ValueError, match="extra"):
        RefineConfig(start=1.0)


def test_the_lowest_start_counts_the_flagged_start_when_there_is_one():
    assert RefineConfig().lowest_start_m == 1.5
    assert RefineConfig(start_invalid_m=0.8).lowest_start_m == 0.8
    assert RefineConfig(start_invalid_m=2.0).lowest_start_m == 1.5
