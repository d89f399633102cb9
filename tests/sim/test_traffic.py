"""Moving things: the ego does not see a static world."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim import DriveConfig, DriveStyle, SimConfig, Simulation, TrafficConfig
from lidarodom.sim.presets import _tiny_town


@pytest.fixture(scope="module")
def stop_and_go():
    style = DriveStyle(traffic_stops_per_km=8.0, stop_probability=0.0)
    return SimConfig(seed=5, town=_tiny_town(), drives=[DriveConfig(n_frames=900, style=style, skip_s=5.0)])


def _ahead(points, max_range):
    az = np.degrees(np.arctan2(points[:, 1], points[:, 0]))
    r = np.hypot(points[:, 0], points[:, 1])
    return (np.abs(az) < 6) & (r > 4.0) & (r < max_range) & (points[:, 2] > -1.5) & (points[:, 2] < -0.5)


@pytest.mark.slow
def test_a_car_waits_ahead_when_the_ego_stops_behind_traffic(stop_and_go):
    sim = Simulation(stop_and_go)
    drive = sim.drives[0]
    stops = [(t0, t1) for _, t0, t1 in drive.trajectory.traffic_stops if t0 > 1.0 and t1 < drive.frame_times[-1]]
    assert stops, "the drive should stop behind traffic at least once"
    t0, t1 = stops[0]
    k = int(np.searchsorted(drive.frame_times, (t0 + t1) / 2))
    with_lead = sim.render(0, k).points
    assert _ahead(with_lead, 9.5).sum() > 20  # the car's body, 7 m ahead
    alone = Simulation(stop_and_go.model_copy(update={"traffic": TrafficConfig(lead_cars=False)})).render(0, k)
    assert _ahead(alone.points, 9.5).sum() < _ahead(with_lead, 9.5).sum() / 4


def test_moving_objects_are_seen_and_move(tiny_sim):
    drive = tiny_sim.drives[0]
    counts = []
    for k in range(0, drive.config.n_frames, 10):
        centers, *_ = drive.traffic.boxes_at(float(drive.frame_times[k]), drive.T_world_lidar[k, :2, 3])
        counts.append(len(centers))
    assert min(counts) > 0
    t = 3.0
    a, *_ = drive.traffic.boxes_at(t, drive.T_world_lidar[0, :2, 3])
    b, *_ = drive.traffic.boxes_at(t + 1.0, drive.T_world_lidar[0, :2, 3])
    n = min(len(a), len(b))
    assert np.abs(a[:n] - b[:n]).max() > 0.5


def test_parked_cars_pull_out():
    from lidarodom.sim.traffic import Traffic
    from lidarodom.sim.world import build_world

    world = build_world(_tiny_town(), seed=1)
    assert len(world.leaving_spots) > 3
    sim = Simulation(SimConfig(seed=1, town=_tiny_town(), drives=[DriveConfig(n_frames=50)]))
    traffic: Traffic = sim.drives[0].traffic
    before = traffic._leaving_cars(-1.0)
    after = traffic._leaving_cars(1e4)
    assert len(before) == len(sim.world.leaving_spots) and len(after) == 0
    k = int(np.argmin(traffic._t_leave))
    t = traffic._t_leave[k]
    moved = traffic._leaving_cars(t + 4.0)[k] - traffic._leaving_cars(t)[k]
    assert 8.0 < np.hypot(*moved[:2]) < 13.0  # 1.5 m/s^2 for 4 s


def test_casting_moving_objects_only_in_their_azimuth_windows_loses_nothing(tiny_sim):
    from lidarodom.sim.lidar import sweep

    drive = tiny_sim.drives[0]
    traj = drive.trajectory

    def pose_at(times):
        st = traj.sample(times)
        return st["x"], st["y"], st["yaw"]

    hits_on_moving = []
    for k in (5, 30, 55):
        t = float(drive.frame_times[k])
        dynamic = drive.traffic.caster_at(t - 0.05, drive.T_world_lidar[k, :2, 3])
        assert dynamic.n_triangles > 0
        windowed = sweep(
            tiny_sim.sensor, tiny_sim.config.lidar, pose_at, [tiny_sim._static, dynamic], t, np.random.default_rng(k)
        )
        dynamic.azimuth_windows = None
        full = sweep(
            tiny_sim.sensor, tiny_sim.config.lidar, pose_at, [tiny_sim._static, dynamic], t, np.random.default_rng(k)
        )
        np.testing.assert_array_equal(windowed.ranges_m, full.ranges_m)
        static_only = sweep(
            tiny_sim.sensor, tiny_sim.config.lidar, pose_at, [tiny_sim._static], t, np.random.default_rng(k)
        )
        hits_on_moving.append(int(np.sum(static_only.ranges_m != full.ranges_m)))
    assert max(hits_on_moving) > 10  # the check above did involve moving objects


def test_a_pedestrian_in_the_ego_path_is_not_drawn_around_the_sensor(tiny_sim):
    # Pedestrians do not step aside; one the car drives through would enclose an HDL-64E
    # (1.73 m up, below a pedestrian's 1.78 m) and blank the whole scan.
    traffic = tiny_sim.drives[0].traffic
    t = 3.0
    u = (traffic._ped_phase + traffic._ped_speed * t / traffic._ped_len) % 2.0
    u = np.where(u < 1.0, u, 2.0 - u)
    pedestrians = traffic._ped_p0 + (traffic._ped_p1 - traffic._ped_p0) * u[:, None]
    sensor_xy = pedestrians[0] + np.array([0.1, 0.0])  # right where a pedestrian stands
    centers, sizes, _, _ = traffic.boxes_at(t, sensor_xy)
    near = np.hypot(centers[:, 0] - sensor_xy[0], centers[:, 1] - sensor_xy[1])
    assert len(centers) and near.min() > traffic.cfg.pedestrian_min_distance_m
