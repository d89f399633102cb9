"""The wide preset (issue 11): roads outside the town, the envelope, sensor mounts and faults, new sensors."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from lidarodom.sensors import OS1_64, OS1_128, VLP16, get_sensor, packet_sensors
from lidarodom.sim import Simulation, make_preset
from lidarodom.sim.lidar import LidarConfig, SensorMount, mount_rotation, sweep
from lidarodom.sim.meshes import MeshBuilder
from lidarodom.sim.presets import WIDE_TEST_SENSOR, WIDE_TRAIN_SENSORS
from lidarodom.sim.raycast import RayCaster

EXACT = LidarConfig(dropout_probability=0.0, range_noise_std_m=0.0, random_phase=False)


def _standing(t):
    n = len(t)
    return np.zeros(n), np.zeros(n), np.zeros(n)


def _room() -> RayCaster:
    """Flat ground (top at z = 0) and four walls 25-40 m away, 40 m high."""
    mb = MeshBuilder()
    mb.add_box((0.0, 0.0, -0.5), (200.0, 200.0, 1.0), 0.0, "asphalt")
    for center, size in (((30, 0, 20), (1, 80, 40)), ((-40, 0, 20), (1, 80, 40)), ((0, 25, 20), (80, 1, 40))):
        mb.add_box(center, size, 0.0, "facade")
    mb.add_box((0, -35, 20), (80, 1, 40), 0.0, "facade")
    return RayCaster(*mb.build())


def _small_wide(seed: int, keep=("02", "03", "05"), frames: int = 12):
    """A few of the wide preset's drives (no town: seconds), shortened."""
    cfg = make_preset("wide", seed=seed)
    cfg.drives = [d.model_copy(update={"n_frames": frames}) for d in cfg.drives if d.sequence in keep]
    return cfg


@pytest.fixture(scope="module")
def wide_sim() -> Simulation:
    return Simulation(make_preset("wide", seed=0))  # plans every drive (the town included), renders nothing


def test_the_split_holds_out_scenes_and_a_sensor():
    cfg = make_preset("wide", seed=0)
    roles = {r: [d for d in cfg.drives if d.role == r] for r in ("train", "val", "test")}
    assert [len(v) for v in roles.values()] == [8, 2, 2]
    assert sum(d.n_frames for d in roles["train"]) > 3000

    def scene(d):
        return d.road.kind if d.road is not None else f"town {d.areas}"

    train_scenes = {scene(d) for d in roles["train"]}
    assert {"highway", "rural", "fields", "carpark", "suburb", "town A"} <= train_scenes
    assert not {scene(d) for d in roles["test"]} & train_scenes  # avenue and town B: never trained on
    assert {d.sensor for d in roles["train"]} == set(WIDE_TRAIN_SENSORS)  # every training sensor trains
    assert {d.sensor for d in roles["test"]} == {WIDE_TEST_SENSOR} and WIDE_TEST_SENSOR not in WIDE_TRAIN_SENSORS
    mounts = [d.mount for d in cfg.drives]
    assert all(1.4 <= m.height_m <= 2.2 and abs(m.pitch_deg) <= 3 and abs(m.roll_deg) <= 3 for m in mounts)
    assert len({(m.height_m, m.pitch_deg, m.roll_deg) for m in mounts}) == len(mounts)  # drawn per drive
    assert any(d.lidar.dead_lasers for d in cfg.drives) and any(d.lidar.blocked_sectors_deg for d in cfg.drives)
    # --sensor: one sensor for every drive; faults drawn for that sensor
    forced = make_preset("wide", seed=0, sensor="vlp16")
    assert {d.sensor for d in forced.drives} == {"vlp16"} and forced.sensor == "vlp16"
    assert all(b < 16 for d in forced.drives for b in d.lidar.dead_lasers)


@pytest.mark.slow
def test_same_seed_same_bytes_other_seed_other_bytes():
    def digest(sim, order):
        h = hashlib.sha1()
        for i, k in order:
            frame = sim.render(i, k)
            h.update(frame.points.tobytes())
            h.update(frame.T_world_lidar.tobytes())
        return h.hexdigest()

    frames = [(0, 3), (1, 0), (2, 7), (1, 5)]
    a, b = Simulation(_small_wide(1)), Simulation(_small_wide(1))
    assert digest(a, frames) == digest(b, frames)
    assert digest(a, frames[:1]) == digest(b, frames[:1])  # the order of rendering does not matter
    np.testing.assert_array_equal(a.drives[1].instruments.as_table(), b.drives[1].instruments.as_table())
    other = Simulation(_small_wide(2))
    assert digest(other, frames) != digest(a, frames)


@pytest.mark.slow
def test_the_envelope_from_the_ground_truth(wide_sim):
    by_seq = {d.config.sequence: d for d in wide_sim.drives}
    truth = {}
    for seq, d in by_seq.items():
        st = d.trajectory.sample(d.instruments.t)
        truth[seq] = st["speed"], st["yaw_rate"]
    highway = [s for s, d in by_seq.items() if d.scene == "highway" and d.config.role == "train"]
    v, _ = truth[highway[0]]
    assert v.max() * 3.6 > 100.0 and v.min() < 0.5  # from standing to motorway speed
    assert max(np.abs(v * w).max() for v, w in truth.values()) > 4.0  # lateral acceleration
    tight = [np.any((v > 1.0) & (v * 3.6 <= 15.0) & (np.abs(w) > np.radians(12))) for v, w in truth.values()]
    assert sum(tight) >= 2  # turns at walking pace (town corners, the car park's U-turns)
    for d in wide_sim.drives:  # jerk-limited: bounded by (max accel + max brake) / window
        v = d.instruments.speed_true
        a = (v[10:] - v[:-10]) / 0.1
        jerk = (a[10:] - a[:-10]) / 0.1
        style = d.config.style
        assert np.abs(jerk).max() <= (style.max_accel + style.max_brake) / style.jerk_window_s * 1.1 + 0.2
    graded = [d for d in wide_sim.drives if d.trajectory.z is not None and np.ptp(d.trajectory.z) > 5.0]
    assert graded, "some road climbs"


def test_on_a_grade_the_speed_is_the_3d_speed_and_the_car_pitches():
    cfg = _small_wide(0, keep=("03",), frames=200)  # the sporty rural road, here with grades up to 10 %
    cfg.drives[0].road.max_grade = 0.10
    sim = Simulation(cfg)
    d = sim.drives[0]
    T = d.T_world_lidar
    rel = np.linalg.inv(T[:-1]) @ T[1:]
    speed_poses = np.linalg.norm(rel[:, :3, 3], axis=1) / 0.1
    t = d.instruments.t
    means = [d.instruments.speed_true[(t > a) & (t <= b)].mean() for a, b in zip(d.frame_times[:-1], d.frame_times[1:])]
    st = d.trajectory.sample(d.frame_times)
    assert np.ptp(st["z"]) > 0.5 and np.abs(st["pitch"]).max() > np.radians(1.0)
    # SPEC: speed = |translation of T_{t-1}^-1 T_t| / dt; the sensor's lever on a changing pitch is all that differs
    np.testing.assert_allclose(speed_poses, means, atol=0.06)
    yaw_poses = np.arctan2(rel[:, 1, 0], rel[:, 0, 0]) / 0.1
    yaw_means = [
        d.instruments.yaw_rate_true[(t > a) & (t <= b)].mean() for a, b in zip(d.frame_times[:-1], d.frame_times[1:])
    ]
    np.testing.assert_allclose(yaw_poses, yaw_means, atol=np.radians(0.3))


def test_a_tilted_sensor_sees_the_ground_tilted_by_its_mount():
    mount = SensorMount(height_m=1.6, pitch_deg=2.5, roll_deg=-1.5)
    sw = sweep(VLP16, EXACT, _standing, [_room()], 0.1, np.random.default_rng(0), mount=mount)
    pts = sw.points()[:, :3].astype(np.float64)
    level = sweep(VLP16, EXACT, _standing, [_room()], 0.1, np.random.default_rng(0)).points()
    expected = mount_rotation(mount).T @ np.array([0.0, 0.0, 1.0])  # the road's up axis, seen by the sensor
    # ground points: those within 0.1 m of the expected plane (the walls are metres off it)
    ground = pts[np.abs(pts @ expected + 1.6) < 0.1]
    assert len(ground) > 5000
    centred = ground - ground.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    normal *= np.sign(normal[2])
    assert np.degrees(np.arccos(min(normal @ expected, 1.0))) < 0.05
    assert abs(ground.mean(axis=0) @ normal + 1.6) < 0.01  # the mount height
    # the slope along x is the pitch: ground ahead appears higher when the sensor tips forward
    assert -normal[0] / normal[2] == pytest.approx(np.tan(np.radians(2.5)) / np.cos(np.radians(1.5)), abs=1e-3)
    level_ground = level[(level[:, 2] < -1.0) & (np.hypot(level[:, 0], level[:, 1]) < 20.0)]
    assert np.abs(level_ground[:, 2] + VLP16.mount_height_m).max() < 0.02  # level: z = -height


def test_dead_lasers_and_blocked_sectors_return_nothing():
    dead = [list(VLP16.beam_elevations_deg).index(-3), list(VLP16.beam_elevations_deg).index(7)]
    cfg = EXACT.model_copy(update={"dead_lasers": dead, "blocked_sectors_deg": [(80.0, 20.0)]})
    pts = sweep(VLP16, cfg, _standing, [_room()], 0.1, np.random.default_rng(0)).points()
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0])) % 360
    for e in (-3.0, 7.0):
        assert not np.any(np.abs(el - e) < 0.5)
    for e in (-1.0, 1.0, 5.0, 9.0):
        assert np.sum(np.abs(el - e) < 0.5) > 500
    assert not np.any((az > 80.001) & (az < 99.999))  # float32 points: a hair at the sector's edges
    assert np.sum((az >= 100.5) & (az < 120.0)) > 100


def test_the_ouster_sensors():
    for model, n in ((OS1_64, 64), (OS1_128, 128)):
        el = np.array(model.beam_elevations_deg)
        assert model.n_beams == n and (el.max(), el.min()) == (22.5, -22.5)
        np.testing.assert_allclose(np.diff(el), -45.0 / (n - 1), atol=1e-3)  # uniform over 45 degrees
        assert model.points_per_revolution == n * 1024 and model.rotation_hz == 10.0
        assert model.packets is None and model.name not in packet_sensors()
        assert get_sensor(model.name) is model
    pts = sweep(OS1_64, EXACT, _standing, [_room()], 0.1, np.random.default_rng(0)).points()
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    gap = np.abs(el[:, None] - np.array(OS1_64.beam_elevations_deg)[None])
    assert gap.min(axis=1).max() < 1e-3 and len(np.unique(gap.argmin(axis=1))) == 64  # every beam, nothing between
    assert len(pts) > 0.7 * 64 * 1024  # the upper beams pass over the walls into the sky
