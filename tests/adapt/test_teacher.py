"""The adapt teacher: KISS-ICP forward and backward, its labels, noise estimates and rules.

The known-answer tests build a TeacherRun by hand (a constant-speed arc, whose chord and
yaw over any scan gap are known in closed form) and perturb one pass at chosen scans; the
end-to-end test runs KISS-ICP over a short simulated town drive with a turn.
"""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.adapt.teacher import (
    BOTH_COLD,
    COLD_SIGMA_FLOOR_MPS,
    COLD_SIGMA_FLOOR_RADS,
    DISAGREE,
    NON_FINITE,
    REASONS,
    SIGMA_FLOOR_MPS,
    SIGMA_FLOOR_RADS,
    TOO_FAR,
    TOO_FEW_POINTS,
    TeacherLabels,
    TeacherRun,
    teacher_labels,
    teacher_poses,
)
from lidarodom.geometry import invert_transforms, transform_from_xy_yaw, yaw_of

V, W, DT = 5.0, 0.3, 0.1  # m/s, rad/s (a left turn), s
R = V / W


def _arc(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses and times of a constant-speed left arc, scan i at t = i * DT."""
    t = DT * np.arange(n)
    return transform_from_xy_yaw(R * np.sin(W * t), R * (1 - np.cos(W * t)), W * t), t


def _chord_speed(k: int) -> float:
    return 2 * R * np.sin(W * k * DT / 2) / (k * DT)


def _run(n: int = 20, forward=None, backward=None, points=None) -> TeacherRun:
    P, _ = _arc(n)
    fwd = P.copy() if forward is None else forward
    # The backward pass lives in its own world frame: its first scan's, the sequence's last.
    bwd = invert_transforms(P[-1]) @ P if backward is None else backward
    pts = np.full(n, 1000, np.int64) if points is None else points
    return TeacherRun(fwd, bwd, pts, pts.copy(), 1.0)


def _pair(labels: TeacherLabels, j: int, i: int) -> int:
    (hit,) = np.flatnonzero((labels.earlier == j) & (labels.later == i))
    return int(hit)


def _touching(labels: TeacherLabels, scan: int) -> np.ndarray:
    return (labels.earlier == scan) | (labels.later == scan)


def test_exact_labels_of_an_arc_for_every_scan_gap():
    run = _run()
    _, t = _arc(20)
    lab = teacher_labels(run, t)
    assert len(lab) == 19 + 18 + 17 and lab.earlier.dtype == np.int64 and lab.later.dtype == np.int64
    for k in (1, 2, 3):
        m = lab.step == k
        np.testing.assert_allclose(lab.speed[m], _chord_speed(k), rtol=1e-12)
        np.testing.assert_allclose(lab.yaw_rate[m], W, rtol=1e-12)  # left turn: positive
        np.testing.assert_allclose(lab.dt[m], k * DT, rtol=1e-12)
    assert lab.keep.all() and set(lab.reason) == {""} and lab.counts() == {}
    two = np.isfinite(lab.disagreement_speed)
    np.testing.assert_allclose(lab.disagreement_speed[two], 0.0, atol=1e-9)
    np.testing.assert_allclose(lab.sigma_speed[two], SIGMA_FLOOR_MPS)  # agreement is no better than the floor
    np.testing.assert_allclose(lab.sigma_yaw[two], SIGMA_FLOOR_RADS)


def test_disagreement_drops_exactly_the_perturbed_pairs():
    P, t = _arc(20)
    bwd = invert_transforms(P[-1]) @ P
    bwd[8] = bwd[8] @ transform_from_xy_yaw(0.0, 0.0, np.radians(2.0))  # a yaw error at scan 8
    bwd[14] = bwd[14] @ transform_from_xy_yaw(0.5, 0.0, 0.0)  # a 0.5 m slip at scan 14
    lab = teacher_labels(_run(backward=bwd), t)
    bad = _touching(lab, 8) | _touching(lab, 14)
    assert bad.sum() == 12
    assert set(lab.reason[bad]) == {DISAGREE} and not lab.keep[bad].any()
    assert lab.keep[~bad].all()
    assert lab.counts() == {DISAGREE: 12}
    # A rotation about scan 8's own origin changes no translation length: only the yaw disagrees.
    yawed = _touching(lab, 8)
    np.testing.assert_allclose(lab.disagreement_speed[yawed], 0.0, atol=1e-9)
    np.testing.assert_allclose(lab.disagreement_yaw[yawed], np.radians(2.0) / lab.dt[yawed], rtol=1e-9)
    np.testing.assert_allclose(lab.sigma_yaw[yawed], lab.disagreement_yaw[yawed] / np.sqrt(2))
    kept = lab.kept()
    assert len(kept) == len(lab) - 12 and kept.keep.all()
    np.testing.assert_allclose(kept.speed[kept.step == 2], _chord_speed(2), rtol=1e-12)


def test_a_cold_pass_is_ignored_where_the_other_is_warm():
    P, t = _arc(20)
    fwd, bwd = P.copy(), invert_transforms(P[-1]) @ P
    fwd[1] = fwd[1] @ transform_from_xy_yaw(0.3, 0.1, np.radians(3.0))  # forward is cold at the start
    bwd[19] = bwd[19] @ transform_from_xy_yaw(0.3, -0.1, np.radians(-3.0))  # backward at the end
    lab = teacher_labels(_run(forward=fwd, backward=bwd), t, start_up=2)
    assert lab.keep.all()
    for k in (1, 2, 3):
        np.testing.assert_allclose(lab.speed[lab.step == k], _chord_speed(k), rtol=1e-12)
    np.testing.assert_allclose(lab.yaw_rate, W, rtol=1e-12)
    one_pass = (lab.earlier < 2) | (lab.later >= 18)
    assert np.isnan(lab.disagreement_speed[one_pass]).all() and np.isnan(lab.disagreement_yaw[one_pass]).all()
    assert np.isfinite(lab.disagreement_speed[~one_pass]).all()
    np.testing.assert_allclose(lab.sigma_speed[one_pass], COLD_SIGMA_FLOOR_MPS)
    np.testing.assert_allclose(lab.sigma_yaw[one_pass], COLD_SIGMA_FLOOR_RADS)
    assert COLD_SIGMA_FLOOR_MPS > SIGMA_FLOOR_MPS and COLD_SIGMA_FLOOR_RADS > SIGMA_FLOOR_RADS


@pytest.mark.parametrize(("n", "both_cold"), [(4, [(1, 2)]), (5, [])])
def test_only_pairs_where_both_passes_are_cold_are_dropped(n, both_cold):
    _, t = _arc(n)
    lab = teacher_labels(_run(n), t, steps=(1,), start_up=2)
    dropped = [(int(j), int(i)) for j, i in zip(lab.earlier[~lab.keep], lab.later[~lab.keep])]
    assert dropped == both_cold
    assert set(lab.reason[~lab.keep]) <= {BOTH_COLD}
    assert teacher_labels(_run(n), t, steps=(1,), start_up=0).keep.all()


def test_displacement_rule_drops_the_long_pairs():
    _, t = _arc(20)
    lab = teacher_labels(_run(), t, max_displacement_m=0.75)  # k=1: 0.5 m, k=2: 1.0 m, k=3: 1.5 m
    assert lab.keep[lab.step == 1].all()
    assert set(lab.reason[lab.step > 1]) == {TOO_FAR}
    assert lab.counts() == {TOO_FAR: 18 + 17}
    assert teacher_labels(_run(), t).keep.all()  # the default 1.7 m keeps all three


def test_non_finite_poses_and_too_few_points():
    P, t = _arc(20)
    fwd = P.copy()
    fwd[10] = np.nan
    points = np.full(20, 1000, np.int64)
    points[5] = 10
    points[0] = 10  # scan 0's pairs are forward-cold, but the backward pass registers the same points
    lab = teacher_labels(_run(forward=fwd, points=points), t, min_points=100)
    assert set(lab.reason[_touching(lab, 10)]) == {NON_FINITE}
    assert set(lab.reason[_touching(lab, 5) & ~_touching(lab, 10)]) == {TOO_FEW_POINTS}
    assert set(lab.reason[_touching(lab, 0)]) == {TOO_FEW_POINTS}
    counts = lab.counts()
    assert list(counts) == [r for r in REASONS if r in counts]  # in rule order
    assert sum(counts.values()) + lab.keep.sum() == len(lab)
    assert teacher_labels(_run(points=points), t).keep.all()  # off unless asked for


def test_shape_and_option_errors():
    _, t = _arc(20)
    run = _run()
    with pytest.raises(ValueError, match="times"):
        teacher_labels(run, t[:-1])
    with pytest.raises(ValueError, match="non-monotonic"):
        teacher_labels(run, t[::-1])
    for steps in [(0,), (1, 1), (1.5,), ()]:
        with pytest.raises(ValueError, match="steps"):
            teacher_labels(run, t, steps=steps)
    with pytest.raises(ValueError, match="start_up"):
        teacher_labels(run, t, start_up=-1)
    with pytest.raises(ValueError, match="min_points"):
        teacher_labels(run, t, min_points=2.5)
    with pytest.raises(ValueError, match="max_disagreement_mps"):
        teacher_labels(run, t, max_disagreement_mps=0.0)
    with pytest.raises(ValueError, match="max_displacement_m"):
        teacher_labels(run, t, max_displacement_m=float("nan"))
    with pytest.raises(TypeError):
        teacher_labels(run, t, (1,))  # options are keyword-only
    P, _ = _arc(20)
    pts = np.ones(20, np.int64)
    with pytest.raises(ValueError, match="backward"):
        TeacherRun(P, P[:-1], pts, pts, 1.0)
    with pytest.raises(ValueError, match="forward"):
        TeacherRun(P[:, :3], P, pts, pts, 1.0)
    with pytest.raises(ValueError, match="backward_points"):
        TeacherRun(P, P, pts, pts[:-1], 1.0)
    lab = teacher_labels(run, t)
    with pytest.raises(ValueError, match="speed"):
        TeacherLabels(**{**lab.__dict__, "speed": lab.speed[:-1]})


def _box_scene(rng: np.random.Generator) -> np.ndarray:
    """Points on the floor, four walls and three pillars of a 40 m x 30 m hall, seen from its middle."""
    floor = np.c_[rng.uniform(-20, 20, 2000), rng.uniform(-15, 15, 2000), np.full(2000, -1.8)]
    a, h = rng.uniform(-1, 1, 1000), rng.uniform(-1.8, 4, 1000)
    walls = [np.c_[np.full(1000, x), 15 * a, h] for x in (-20, 20)] + [
        np.c_[20 * a, np.full(1000, y), h] for y in (-15, 15)
    ]
    centres = np.repeat([[5.0, 4.0], [-7.0, -3.0], [9.0, -8.0]], 300, axis=0)
    pillars = np.c_[centres + rng.normal(0, 0.2, (900, 2)), rng.uniform(-1.8, 3, 900)]
    return np.concatenate([floor, *walls, pillars])


def test_teacher_poses_reads_each_scan_twice_and_counts_points():
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed (pip install 'lidarodom[baseline]')")
    scene = _box_scene(np.random.default_rng(0))
    scan = np.r_[scene, np.full((5, 3), np.nan)]  # non-finite rows are dropped, not registered
    reads, ticks = [], []
    run = teacher_poses(lambda i: reads.append(i) or scan, 4, on_scan=lambda: ticks.append(1))
    assert reads == [0, 1, 2, 3, 3, 2, 1, 0] and len(ticks) == 8
    assert run.forward.shape == run.backward.shape == (4, 4, 4) and run.ms_per_scan > 0
    assert run.forward_points.dtype == np.int64 and (run.forward_points > 0).all()
    assert (run.forward_points < len(scene)).all()  # what is left after the voxel downsampling
    np.testing.assert_array_equal(run.forward_points, run.backward_points)
    np.testing.assert_allclose(run.forward, np.broadcast_to(np.eye(4), (4, 4, 4)), atol=1e-2)  # a static scene
    with pytest.raises(ValueError, match="scan 0"):
        teacher_poses(lambda i: scan[:, :2], 3)
    with pytest.raises(ValueError, match="n_scans"):
        teacher_poses(lambda i: scan, 1)


@pytest.mark.slow
def test_kiss_icp_teacher_on_a_simulated_town_drive_with_a_turn():
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed (pip install 'lidarodom[baseline]')")
    from lidarodom.sim import DriveConfig, DriveStyle, SimConfig, Simulation

    # Seed 7 from 20 s: 8-34 km/h with a right turn of up to 29 deg/s over 36 of the 60 scans.
    drive_cfg = DriveConfig(sequence="00", n_frames=60, areas="A", skip_s=20.0, style=DriveStyle(turn_weight=3.0))
    sim = Simulation(SimConfig(seed=7, sensor="vlp16", drives=[drive_cfg]))
    drive = sim.drives[0]
    scans = [frame.points for frame in sim.iter_frames(0)]
    lab = teacher_labels(teacher_poses(lambda i: scans[i], len(scans)), drive.frame_times)
    counts = lab.counts()
    assert sum(counts.values()) + int(lab.keep.sum()) == len(lab) == 59 + 58 + 57
    assert set(counts) <= set(REASONS) and lab.keep.mean() > 0.7
    D = invert_transforms(drive.T_world_lidar[lab.earlier]) @ drive.T_world_lidar[lab.later]
    true_speed, true_yaw = np.linalg.norm(D[:, :3, 3], axis=1) / lab.dt, yaw_of(D) / lab.dt
    k = lab.keep
    speed_err_kmh = np.abs(lab.speed - true_speed)[k] * 3.6
    yaw_err_degs = np.degrees(np.abs(lab.yaw_rate - true_yaw))[k]
    # Measured: median 0.56 km/h and 0.35 deg/s, RMS 1.07 km/h and 0.91 deg/s.
    assert np.median(speed_err_kmh) < 1.0 and np.median(yaw_err_degs) < 0.75
    assert np.sqrt(np.mean(speed_err_kmh**2)) < 2.0 and np.sqrt(np.mean(yaw_err_degs**2)) < 2.0
    assert np.all(lab.speed[k] * lab.dt[k] <= 1.7)
