"""Labels from poses and from sampled streams (docs/conventions.md, 'Labels')."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from _shared import KITTI_MINI_SEQUENCES
from lidarodom.geometry import invert_transforms, kitti_line_to_transform, transform_from_xy_yaw
from lidarodom.labels import check_times, mean_over_intervals, mirror_labels, motion_from_poses


def test_straight_line_at_constant_speed():
    t = np.arange(11) * 0.1
    poses = transform_from_xy_yaw(12.5 * t, np.zeros_like(t), np.zeros_like(t))
    speed, yaw_rate = motion_from_poses(poses, t)
    np.testing.assert_allclose(speed, 12.5, rtol=1e-12)
    np.testing.assert_allclose(yaw_rate, 0.0, atol=1e-12)


def test_circle_at_constant_speed_and_yaw_rate():
    radius, omega, dt = 20.0, np.radians(25.0), 0.1  # a left turn: positive yaw rate
    t = np.arange(40) * dt
    poses = transform_from_xy_yaw(radius * np.sin(omega * t), radius * (1 - np.cos(omega * t)), omega * t)
    speed, yaw_rate = motion_from_poses(poses, t)
    np.testing.assert_allclose(yaw_rate, omega, rtol=1e-12)
    # From poses the speed is the chord over dt, within 0.1 % of the arc speed here.
    np.testing.assert_allclose(speed, 2 * radius * np.sin(omega * dt / 2) / dt, rtol=1e-12)
    np.testing.assert_allclose(speed, radius * omega, rtol=1e-3)
    _, right = motion_from_poses(transform_from_xy_yaw(poses[:, 0, 3], -poses[:, 1, 3], -omega * t), t)
    np.testing.assert_allclose(right, -omega, rtol=1e-12)  # a right turn is negative


def test_poses_of_another_frame_are_taken_into_the_sensor_frame():
    t = np.arange(6) * 0.1
    T_world_lidar = transform_from_xy_yaw(3.0 * t, 0.5 * t, 0.2 * t, z=1.7)
    # A camera-like frame: x right, y down, z forward, offset from the LiDAR.
    T_cam_lidar = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1.0]])
    P = T_cam_lidar @ T_world_lidar @ invert_transforms(T_cam_lidar)  # the poses of the camera frame
    speed, yaw_rate = motion_from_poses(P, t, T_pose_sensor=T_cam_lidar)
    ref_speed, ref_yaw = motion_from_poses(T_world_lidar, t)
    np.testing.assert_allclose(speed, ref_speed, rtol=1e-9)
    np.testing.assert_allclose(yaw_rate, ref_yaw, rtol=1e-9)
    np.testing.assert_allclose(yaw_rate, 0.2, rtol=1e-9)


@pytest.mark.parametrize("times", [[0.0, 0.1, 0.1, 0.3], [0.0, 0.2, 0.1, 0.3], [0.0, np.nan, 0.2, 0.3]])
def test_bad_timestamps_are_rejected(times):
    poses = transform_from_xy_yaw(np.arange(4.0), np.zeros(4), np.zeros(4))
    with pytest.raises(ValueError, match="times"):
        motion_from_poses(poses, np.array(times))


def test_pose_and_time_counts_must_agree():
    with pytest.raises(ValueError, match="3 poses but 4 times"):
        motion_from_poses(np.tile(np.eye(4), (3, 1, 1)), np.arange(4.0))
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        motion_from_poses(np.zeros((3, 3, 4)), np.arange(3.0))


def test_mean_of_a_linear_signal_is_its_midpoint_value():
    t = np.linspace(0.0, 10.0, 11)
    edges = np.array([0.05, 0.15, 2.0, 9.99])
    np.testing.assert_allclose(mean_over_intervals(t, 3.0 + 2.0 * t, edges), 3.0 + (edges[1:] + edges[:-1]), rtol=1e-12)


def test_mean_of_a_piecewise_linear_signal_across_samples():
    t, v = np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 0.0])
    np.testing.assert_allclose(mean_over_intervals(t, v, np.array([0.0, 2.0])), [1.0])
    np.testing.assert_allclose(mean_over_intervals(t, v, np.array([0.5, 1.5])), [1.5])  # 0.75 + 0.75 over 1 s
    np.testing.assert_allclose(mean_over_intervals(t, v, np.array([0.0, 0.5, 1.0])), [0.5, 1.5])


def test_mean_of_a_sampled_sine_matches_its_integral():
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)  # 100 Hz, like the simulator's gyro
    v = np.stack([np.sin(3 * t), np.cos(3 * t)], axis=1)
    edges = np.arange(0.0, 2.0 + 1e-9, 0.1)
    a, b = edges[:-1], edges[1:]
    exact = np.stack(
        [(np.cos(3 * a) - np.cos(3 * b)) / (3 * (b - a)), (np.sin(3 * b) - np.sin(3 * a)) / (3 * (b - a))], 1
    )
    np.testing.assert_allclose(
        mean_over_intervals(t, v, edges), exact, atol=8e-5
    )  # trapezoid error <= h^2 max|f"|/12 = 7.5e-5


def test_intervals_outside_the_samples_are_an_error_not_an_extrapolation():
    with pytest.raises(ValueError, match="leaves the sampled span"):
        mean_over_intervals(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([0.5, 1.5]))
    with pytest.raises(ValueError, match="non-finite"):
        mean_over_intervals(np.array([0.0, 1.0]), np.array([1.0, np.nan]), np.array([0.0, 1.0]))


def test_mirror_labels_negates_yaw_rate_only():
    np.testing.assert_allclose(mirror_labels(np.array([[10.0, 0.3], [5.0, -0.1]])), [[10.0, -0.3], [5.0, 0.1]])


def test_check_times_names_the_bad_index():
    with pytest.raises(ValueError, match="frame 2: duplicate timestamp"):
        check_times(np.array([0.0, 0.1, 0.1]))
    with pytest.raises(ValueError, match=r"times.txt: frame 7: non-monotonic"):
        check_times(np.array([0.0, 0.2, 0.1]), where="times.txt", frames=np.array([5, 6, 7]))


def _read_kitti_calib_tr(path) -> np.ndarray:
    for line in path.read_text().splitlines():
        if line.startswith("Tr:"):
            return kitti_line_to_transform(np.array(line.split()[1:], dtype=np.float64))
    raise AssertionError(f"{path} has no Tr line")


def test_real_kitti_pairs_match_the_independently_derived_ground_truth(kitti_mini):
    with (kitti_mini / "derived_motion_gt.csv").open() as f:
        reference = list(csv.DictReader(f))
    assert len(reference) == 63
    checked = 0
    for seq in KITTI_MINI_SEQUENCES:
        seq_dir = kitti_mini / "dataset" / "sequences" / seq
        poses = kitti_line_to_transform(np.loadtxt(kitti_mini / "dataset" / "poses" / f"{seq}.txt")[:10])
        times = np.loadtxt(seq_dir / "times.txt")[:10]
        speed, yaw_rate = motion_from_poses(poses, times, T_pose_sensor=_read_kitti_calib_tr(seq_dir / "calib.txt"))
        for row in (r for r in reference if r["sequence"] == seq):
            i = int(row["frame_from"])
            assert speed[i] * 3.6 == pytest.approx(float(row["speed_kmh_kittigt"]), abs=0.01)
            assert np.degrees(yaw_rate[i]) == pytest.approx(float(row["yawrate_degs_kittigt"]), abs=0.01)
            checked += 1
    assert checked == 63


def test_nominal_period_is_the_median_step_and_ignores_a_lost_scan():
    from lidarodom.labels import nominal_period

    t = np.array([0.0, 0.1003, 0.1998, 0.3001, 0.5, 0.6002])  # jitter, and one lost scan
    assert nominal_period(t) == 0.1  # the set rate: 10 Hz
    assert nominal_period(np.arange(10) * 0.1039) == 0.1  # KITTI's late stamps: a 10 Hz sensor
    assert nominal_period(np.arange(10) * 0.05) == 0.05 and nominal_period(np.arange(10) * 0.2) == 0.2
    assert nominal_period(np.arange(5) * 2.5) == 2.5  # below 1 Hz: as measured
    assert np.isnan(nominal_period(np.array([1.0])))


def test_labels_at_the_reference_period_and_back():
    from lidarodom.labels import REFERENCE_PERIOD_S, from_reference_period, to_reference_period

    labels = np.array([[10.0, 0.2], [20.0, -0.1]])
    at_20hz = to_reference_period(labels, 0.05)  # half the motion per scan: read as half the speed
    np.testing.assert_allclose(at_20hz, labels / 2)
    np.testing.assert_allclose(from_reference_period(at_20hz, 0.05), labels)
    np.testing.assert_allclose(to_reference_period(labels, [0.2, REFERENCE_PERIOD_S]), [[20.0, 0.4], [20.0, -0.1]])
    with pytest.raises(ValueError, match="finite and positive"):
        to_reference_period(labels, 0.0)
    with pytest.raises(ValueError, match="one value or one per label"):
        from_reference_period(labels, [0.1, 0.1, 0.1])
