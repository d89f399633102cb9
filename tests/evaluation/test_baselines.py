"""Baselines: KISS-ICP on real drives, constant velocity and zero motion."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from _shared import polar_points
from lidarodom.evaluation.baselines import constant_velocity, kiss_icp_motion, zero_motion
from lidarodom.image import PAPER_SPEC, field_of_view_mask, make_image
from lidarodom.sources.kitti import read_kitti_bin


def _kitti_sequence(root, seq: str):
    folder = root / "dataset" / "sequences" / seq
    scans = [read_kitti_bin(folder / "velodyne" / f"{i:06d}.bin") for i in range(10)]
    return scans, np.loadtxt(folder / "times.txt")[:10]


def _kitti_truth(root, seq: str):
    with (root / "derived_motion_gt.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["sequence"] == seq]
    return np.array([float(r["speed_kmh_kittigt"]) for r in rows]), np.array(
        [float(r["yawrate_degs_kittigt"]) for r in rows]
    )


@pytest.mark.parametrize("seq", ["02", "05"])
@pytest.mark.slow
def test_kiss_icp_recovers_speed_and_yaw_rate_on_real_straight_drives(kitti_mini, seq):
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed (pip install 'lidarodom[baseline]')")
    scans, times = _kitti_sequence(kitti_mini, seq)
    result = kiss_icp_motion(scans, times)
    speed_kmh, yaw_degs = _kitti_truth(kitti_mini, seq)
    assert result.name == "kiss-icp" and result.ms_per_frame > 0
    assert np.sqrt(np.mean((result.speed * 3.6 - speed_kmh) ** 2)) < 1.5
    assert np.sqrt(np.mean((np.degrees(result.yaw_rate) - yaw_degs) ** 2)) < 0.5


def test_kiss_icp_on_the_papers_field_of_view_runs_and_is_named(kitti_mini):
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed (pip install 'lidarodom[baseline]')")
    scans, times = _kitti_sequence(kitti_mini, "05")
    result = kiss_icp_motion(scans[:4], times[:4], fov=PAPER_SPEC)
    assert result.name == "kiss-icp-fov" and result.speed.shape == (3,)
    assert np.all(np.isfinite(result.speed)) and np.all(result.speed >= 0)


def test_field_of_view_mask_keeps_exactly_the_points_the_image_uses():
    rng = np.random.default_rng(3)
    pts = polar_points(rng.uniform(0, 360, 4000), rng.uniform(-20, 10, 4000), rng.uniform(0.5, 90, 4000))
    mask = field_of_view_mask(pts)
    assert 0 < mask.sum() < len(pts)
    np.testing.assert_allclose(make_image(pts[mask]), make_image(pts), atol=1e-6)
    assert np.all(make_image(pts[~mask]) == 1.0)


def test_constant_velocity_and_zero_floors():
    v, w = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3])
    cv = constant_velocity(v, w)
    np.testing.assert_array_equal(cv.speed, [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(cv.yaw_rate, [0.0, 0.1, 0.2])
    z = zero_motion(3)
    assert z.speed.shape == (3,) and not z.speed.any() and not z.yaw_rate.any()
