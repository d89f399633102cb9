"""Dead reckoning and drift metrics on known answers."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.evaluation.trajectory import dead_reckon, endpoint_error, path_lengths, segment_drift
from lidarodom.geometry import transform_from_xy_yaw
from lidarodom.labels import motion_from_poses


def test_constant_speed_and_yaw_rate_trace_a_circle_of_radius_v_over_w():
    v, w, dt = 10.0, np.radians(20.0), 0.1
    n = int(round(2 * np.pi / w / dt))  # one full turn
    traj = dead_reckon(np.full(n, v), np.full(n, w), dt)
    radius = v / w
    centre = np.array([0.0, radius])  # a left turn from the origin heading +x
    np.testing.assert_allclose(np.hypot(traj[:, 0] - centre[0], traj[:, 1] - centre[1]), radius, rtol=1e-9)
    np.testing.assert_allclose(traj[-1, :2], [0.0, 0.0], atol=1e-6 * radius)
    assert path_lengths(traj)[-1] == pytest.approx(2 * np.pi * radius, rel=1e-3)


def test_straight_drive_and_initial_pose():
    traj = dead_reckon(np.full(10, 5.0), np.zeros(10), 0.1, x0=1.0, y0=2.0, yaw0=np.pi / 2)
    np.testing.assert_allclose(traj[-1], [1.0, 7.0, np.pi / 2], atol=1e-12)


def test_dead_reckoning_inverts_motion_from_poses_on_an_arc():
    t = np.arange(30) * 0.1
    w = 0.3
    poses = transform_from_xy_yaw(8 / w * np.sin(w * t), 8 / w * (1 - np.cos(w * t)), w * t)
    speed, yaw_rate = motion_from_poses(poses, t)
    # Chord speeds integrated as arcs overshoot by the chord/arc ratio only (1e-4 here).
    traj = dead_reckon(speed, yaw_rate, np.diff(t))
    np.testing.assert_allclose(traj[:, :2], poses[:, :2, 3], atol=2e-3)


def test_segment_drift_of_a_perfect_and_of_a_scaled_estimate():
    rng = np.random.default_rng(0)
    n = 3000
    v = 8 + 2 * np.sin(np.arange(n) / 200)
    w = 0.01 * np.sin(np.arange(n) / 90) + rng.normal(0, 0.002, n)  # gentle: chords ~ segment lengths
    gt = dead_reckon(v, w, 0.1)
    perfect = segment_drift(gt, gt)
    assert perfect["translation_pct"] == pytest.approx(0.0, abs=1e-9)
    assert [s["length_m"] for s in perfect["segments"]] == [100, 200, 300, 400, 500, 600, 700, 800]
    scaled = segment_drift(gt, dead_reckon(1.02 * v, w, 0.1))  # 2 % too fast, same heading
    assert scaled["translation_pct"] == pytest.approx(2.0, rel=0.05)
    assert scaled["rotation_deg_per_100m"] == pytest.approx(0.0, abs=1e-6)
    biased = segment_drift(gt, dead_reckon(v, w + np.radians(0.5), 0.1))  # 0.5 deg/s gyro bias
    assert biased["rotation_deg_per_100m"] > 0.1


def test_short_drive_has_no_segments_and_endpoint_error():
    gt = dead_reckon(np.full(20, 5.0), np.zeros(20), 0.1)  # 10 m
    assert np.isnan(segment_drift(gt, gt)["translation_pct"])
    est = dead_reckon(np.full(20, 5.5), np.zeros(20), 0.1)
    end = endpoint_error(gt, est)
    assert end["endpoint_error_m"] == pytest.approx(1.0) and end["endpoint_error_pct"] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="same shape"):
        segment_drift(gt, est[:-1])


def test_in_pose_frame_gives_the_recordings_own_poses_back():
    """KITTI's poses P_i = T_cam0(0)_cam0(i) with Tr = T_cam0_velo: the planar LiDAR track of the same
    motion, put into the pose frame from the first pose, is P itself (here from a pose that is not
    the identity, as a later part of a drive starts)."""
    from _synthetic import KITTI_TR, arc_motion
    from lidarodom.evaluation.trajectory import in_pose_frame, kitti_text
    from lidarodom.geometry import invert_transforms

    tr = np.eye(4)
    tr[:3, :4] = KITTI_TR.reshape(3, 4)
    u, _, vt = np.linalg.svd(tr[:3, :3])
    tr[:3, :3] = u @ vt  # exactly orthonormal (its 12 printed digits are so to ~1e-8 only): an exact answer
    _, T_lidar = arc_motion(40, 0.1, 9.0, 0.25)  # LiDAR poses from the identity
    start = transform_from_xy_yaw(3.0, -4.0, 0.7)
    P = start @ tr @ T_lidar @ invert_transforms(tr)  # the recording's poses, starting at `start`'s
    planar = np.column_stack([T_lidar[:, 0, 3], T_lidar[:, 1, 3], np.arctan2(T_lidar[:, 1, 0], T_lidar[:, 0, 0])])
    got = in_pose_frame(planar, start_pose=P[0], T_pose_sensor=tr)
    np.testing.assert_allclose(got, P, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[0], P[0], rtol=0, atol=1e-15)  # it starts at the recording's first pose
    lines = [np.array(line.split(), float) for line in kitti_text(got).splitlines()]
    np.testing.assert_allclose(np.array(lines), got[:, :3, :4].reshape(-1, 12), rtol=1e-8, atol=1e-12)
    with pytest.raises(ValueError, match="T_pose_sensor must be a finite 4x4"):
        in_pose_frame(planar, start_pose=P[0], T_pose_sensor=tr[:3])
