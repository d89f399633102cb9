"""Stops behind traffic have a car ahead: standing a few metres ahead in the ego lane, moving off first."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim import DriveConfig, DriveStyle, SimConfig, Simulation, TrafficConfig
from lidarodom.sim.presets import _tiny_town

LEAD_LENGTH_M = 4.5


@pytest.fixture(scope="module")
def stop_and_go():
    style = DriveStyle(traffic_stops_per_km=8.0, stop_probability=0.0)
    config = SimConfig(seed=5, town=_tiny_town(), drives=[DriveConfig(n_frames=900, style=style, skip_s=5.0)])
    sim = Simulation(config)
    drive = sim.drives[0]
    stops = [(t0, t1) for _, t0, t1 in drive.trajectory.traffic_stops if t0 > 1.0 and t1 < drive.frame_times[-1]]
    assert stops, "the drive should stop behind traffic at least once"
    return config, sim, stops


def _in_ego_lane_ahead(points: np.ndarray) -> np.ndarray:
    """Returns from 0.3-1.4 m above the road, within 1 m of the sensor's x axis, 2-30 m ahead."""
    return (
        (points[:, 0] > 2.0)
        & (points[:, 0] < 30.0)
        & (np.abs(points[:, 1]) < 1.0)
        & (points[:, 2] > -1.5)
        & (points[:, 2] < -0.4)
    )


def _relative(drive, frame: int, xy: np.ndarray) -> np.ndarray:
    """World xy -> the sensor frame of ``frame`` (x forward, y left)."""
    T = drive.T_world_lidar[frame]
    return (xy - T[:2, 3]) @ T[:2, :2]


@pytest.mark.slow
def test_a_scan_during_a_traffic_stop_sees_the_lead_car_a_few_metres_ahead_in_the_lane(stop_and_go):
    config, sim, stops = stop_and_go
    drive = sim.drives[0]
    for t0, t1 in stops:
        k = int(np.searchsorted(drive.frame_times, (t0 + t1) / 2))
        points = sim.render(0, k).points
        ahead = points[_in_ego_lane_ahead(points)]
        assert len(ahead) > 100, f"stop at {t0:.1f}-{t1:.1f} s: {len(ahead)} returns ahead in the lane"
        # The lead stands 7 m ahead (centre to centre): its rear is 7 - 2.25 = 4.75 m from the sensor.
        rear = np.percentile(ahead[:, 0], 5)
        assert 4.3 < rear < 5.5, f"the car ahead's rear at {rear:.2f} m"
    alone = Simulation(config.model_copy(update={"traffic": TrafficConfig(lead_cars=False)}))
    t0, t1 = stops[0]
    k = int(np.searchsorted(drive.frame_times, (t0 + t1) / 2))
    without = alone.render(0, k).points
    near = (without[:, 0] < 7.0) & _in_ego_lane_ahead(without)
    assert near.sum() < 10  # the returns above were the lead car's


def test_the_lead_car_moves_off_just_before_the_ego_and_draws_away(stop_and_go):
    _, sim, stops = stop_and_go
    drive = sim.drives[0]
    traffic = drive.traffic
    t0, t1 = stops[0]
    ((s_stand, t_go, _, _),) = [lead for lead in traffic._leads if lead[2] <= t0 <= lead[3]]
    for t in (t0 + 1.0, t1 - 1.5, t1):  # on the straight where the ego stops
        k = int(np.searchsorted(drive.frame_times, t))
        (lead,) = traffic._lead_cars(float(drive.frame_times[k]))
        x, y = _relative(drive, k, np.array(lead[:2]))
        assert abs(y) < 0.3, "the lead car is in the ego's lane, straight ahead"
        assert x == pytest.approx(7.0, abs=0.2) if t < t_go else x > 7.5  # it moved off first
    times = np.array([t1 + 2.0, t1 + 5.0, t1 + 8.0])
    gap_along_path = traffic._lead_s(s_stand, t_go, times) - drive.trajectory.sample(times)["s"]
    assert np.all(np.diff(gap_along_path) > 2.0), gap_along_path


def test_the_lead_car_comes_into_range_and_leaves_it_without_jumping(stop_and_go):
    _, sim, _ = stop_and_go
    drive = sim.drives[0]
    traffic = drive.traffic
    radius = traffic.cfg.draw_radius_m
    for s_stand, t_go, t_first, t_last in traffic._leads:
        times = np.arange(max(t_first, float(drive.trajectory.t[0])), t_last, 0.1)
        lead = drive.trajectory.state_at_s(traffic._lead_s(s_stand, t_go, times))
        ego = drive.trajectory.sample(times)
        steps = np.hypot(np.diff(lead["x"]), np.diff(lead["y"]))
        assert steps.max() < 0.1 * 15.0 + 0.05  # at most 15 m/s: no jumps while drawn
        dist = np.hypot(lead["x"] - ego["x"], lead["y"] - ego["y"])
        assert dist.min() >= 7.0 - 0.05
        if np.isfinite(t_first) and t_first > drive.trajectory.t[0]:
            assert dist[0] >= radius - 1.0  # it came into the drawn range from outside
        assert (
            dist[-1] >= radius - 8.0 or traffic._lead_s(s_stand, t_go, np.array([t_last]))[0] >= drive.trajectory.length
        )
