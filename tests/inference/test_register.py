"""Registration of the raw scans polishes the network's estimate where the surfaces pin the motion
(lidarodom.inference.register), and refuses, widening the speed sigma, where they do not."""

from __future__ import annotations

import numpy as np
import pydantic
import pytest

from _shared import STREET_PLANES, planar_street
from lidarodom.inference.register import RegisterConfig, register_estimates, register_pair
from lidarodom.inference.registration import warp_points

SPEED, YAW_RATE, DT = 12.0, 0.15, 0.1  # 43 km/h, 8.6 deg/s, 10 Hz
# The same street without the surfaces that face the direction of travel: ground and the two
# facades along it only.  No registration can see the forward motion there (an open road's case).
CORRIDOR = [STREET_PLANES[0], STREET_PLANES[1], STREET_PLANES[2]]


def _pair(planes=None, speed=SPEED, yaw_rate=YAW_RATE, *, seed=0, n=30_000):
    """Scans t-1 and t (their own frames) of a static scene, sampled independently, 1 cm noise."""
    rng = np.random.default_rng(seed)
    prev = planar_street(rng, n, planes) + rng.normal(0, 0.01, (n, 3))
    nxt = warp_points(planar_street(rng, n, planes), speed=speed, yaw_rate=yaw_rate, dt=DT)
    return prev.astype(np.float32), (nxt + rng.normal(0, 0.01, (n, 3))).astype(np.float32)


@pytest.fixture(scope="module")
def street():
    return _pair()


def test_a_low_start_is_registered_to_the_motion_with_a_sigma_that_covers_it(street):
    reg = register_pair(*street, speed=0.7 * SPEED, yaw_rate=0.0, dt=DT, config=RegisterConfig())
    assert reg.accepted and reg.reason == ""
    assert abs(reg.speed - SPEED) < 0.05 and abs(reg.yaw_rate - YAW_RATE) < 0.005
    floor = RegisterConfig().sigma_floor
    assert floor[0] <= reg.sigma[0] < 0.5 and floor[1] <= reg.sigma[1] < 0.05
    assert reg.inlier_fraction >= 0.6 and reg.forward_information >= RegisterConfig().min_forward_information


def test_without_surfaces_facing_the_travel_the_registration_is_refused_and_the_speed_sigma_grows():
    prev, nxt = _pair(CORRIDOR)
    start = np.array([[0.6 * SPEED, YAW_RATE]])
    sigma, quality = np.array([[0.3, 0.01]]), np.array([0.9])
    est, sig, q, (reg,) = register_estimates([prev], [nxt], (start, sigma, quality), np.array([DT]), RegisterConfig())
    assert not reg.accepted and reg.reason == "forward motion unobservable"
    assert reg.forward_information < RegisterConfig().min_forward_information
    np.testing.assert_array_equal(est, start)  # the network's estimate is kept...
    assert sig[0, 0] >= np.hypot(0.3, reg.speed - start[0, 0]) - 1e-9 and sig[0, 1] == 0.01  # ...less sure of its speed
    assert q[0] == 0.9


def test_a_registration_far_below_the_network_is_a_lock_at_zero_and_refused():
    prev, nxt = _pair(speed=0.0, yaw_rate=0.0)  # the scene did not move, the network says 43 km/h
    reg = register_pair(prev, nxt, speed=SPEED, yaw_rate=0.0, dt=DT, config=RegisterConfig(max_distance_m=2.0))
    assert reg.speed < 0.3 * SPEED
    assert not reg.accepted and reg.reason == "locked near zero motion"


def test_an_unrelated_pair_of_scans_is_refused():
    rng = np.random.default_rng(3)
    prev = _pair()[0]
    noise = rng.uniform(-30, 30, (20_000, 3)).astype(np.float32)  # no surface of scan t-1 in it
    reg = register_pair(prev, noise, speed=SPEED, yaw_rate=0.0, dt=DT, config=RegisterConfig())
    assert not reg.accepted and reg.reason == "few matches"


def test_accepted_estimates_take_the_registration_sigma_and_quality(street):
    start, sigma, quality = np.array([[0.8 * SPEED, 0.0]]), np.array([[0.2, 0.01]]), np.array([0.2])
    est, sig, q, found = register_estimates([street[0]], [street[1]], (start, sigma, quality), np.array([DT]), None)
    np.testing.assert_array_equal(est, start)  # no config: nothing registered
    assert found == []
    est, sig, q, (reg,) = register_estimates(
        [street[0]], [street[1]], (start, sigma, quality), np.array([DT]), RegisterConfig()
    )
    assert reg.accepted
    np.testing.assert_allclose(est[0], (reg.speed, reg.yaw_rate))
    np.testing.assert_allclose(sig[0], reg.sigma)
    assert q[0] == pytest.approx(reg.inlier_fraction) and q[0] >= 0.5  # now valid
    np.testing.assert_array_equal(start, [[0.8 * SPEED, 0.0]])  # the inputs are not written to


def test_the_speed_is_over_the_real_time_between_stamps(street):
    # the same distance over a longer gap is a lower speed: a registration measures a distance
    slow = register_pair(*street, speed=SPEED / 1.04, yaw_rate=YAW_RATE, dt=DT * 1.04, config=RegisterConfig())
    assert slow.accepted and abs(slow.speed * DT * 1.04 - SPEED * DT) < 0.005


def test_shapes_and_settings_are_checked(street):
    with pytest.raises(ValueError, match="2 estimates need as many scan pairs"):
        register_estimates(
            [street[0]], [street[1]], (np.zeros((2, 2)), None, np.zeros(2)), np.ones(2), RegisterConfig()
        )
    with pytest.raises(pydantic.ValidationError):
        RegisterConfig(min_inlier_fraction=1.5)
    with pytest.raises(pydantic.ValidationError):
        RegisterConfig(sigma_factr=2.0)


def test_the_streaming_predictor_registers_each_pair_unless_refinement_is_off(street):
    from lidarodom.inference.predictor import Predictor

    predictor = Predictor.from_checkpoint("default")
    predictor.update(street[0], 0.0)
    registered = predictor.update(street[1], DT)
    assert predictor.registered == 1 and predictor.register_refused == 0
    assert registered.speed == pytest.approx(SPEED, abs=0.05) and registered.valid
    assert registered.yaw_rate == pytest.approx(YAW_RATE, abs=0.005)
    predictor.use_refinement(False).reset()
    predictor.update(street[0], 0.0)
    plain = predictor.update(street[1], DT)
    assert predictor.registered == 1 and abs(plain.speed - SPEED) > 0.05  # the network's own reading


def test_warm_up_registers_a_synthetic_pair_without_touching_the_stream():
    from lidarodom.inference.predictor import Predictor
    from lidarodom.inference.register import warm_up_registration

    warm_up_registration(RegisterConfig())  # compiles or loads the kernels: no error, nothing returned
    predictor = Predictor.from_checkpoint("default")
    predictor.warm_up(runs=1)
    assert predictor.registered == 0 and predictor.last_image is None


def test_a_pair_longer_than_the_period_starts_from_the_network_s_distance(street):
    # a scan was skipped by the clock: 1.5 periods between the stamps.  The network reads the
    # distance per scan, converted to SI at the nominal period; the registration must start from
    # that distance, not from that speed over the longer time.
    period, dt = DT, 1.5 * DT
    prev, nxt = _pair(speed=SPEED * 1.5)  # the scene moved 1.5 * SPEED * DT in the pair
    network = np.array([[SPEED * 1.5 * DT / period, 0.0]])  # a perfect network at the nominal period
    tight = RegisterConfig(max_move_m=0.5)  # from a start 0.9 m off (that speed over dt) it would refuse
    est, _, _, (reg,) = register_estimates(
        [prev], [nxt], (network, None, np.ones(1)), np.array([dt]), tight, periods=np.array([period])
    )
    assert reg.accepted, reg.reason
    assert est[0, 0] == pytest.approx(SPEED * DT * 1.5 / dt, abs=0.05)  # the distance over the real time


def test_the_change_since_the_previous_accepted_registration_widens_the_sigma(street):
    start, sigma, quality = np.array([[SPEED, YAW_RATE]]), np.array([[0.2, 0.01]]), np.array([0.9])
    alone = register_estimates([street[0]], [street[1]], (start, sigma, quality), np.array([DT]), RegisterConfig())
    previous = np.array([[SPEED - 2.0, YAW_RATE]])  # 2 m/s slower one pair before
    after = register_estimates(
        [street[0]], [street[1]], (start, sigma, quality), np.array([DT]), RegisterConfig(), previous
    )
    expected = np.hypot(alone[1][0, 0], 0.5 * abs(after[0][0, 0] - previous[0, 0]))
    assert after[1][0, 0] == pytest.approx(expected) and after[1][0, 0] > 0.9
    assert after[1][0, 1] == pytest.approx(alone[1][0, 1], abs=1e-3)  # the yaw rate did not change


def test_an_image_after_a_scan_is_read_without_registration(street):
    from lidarodom.image import make_image
    from lidarodom.inference.predictor import Predictor

    predictor = Predictor.from_checkpoint("default")
    predictor.update(street[0], 0.0)
    image = make_image(street[1], spec=predictor.spec)
    assert predictor.update_image(image, DT) is not None  # no scan t to register against: the network's
    assert predictor.registered == 0
