"""The town and the drives: areas, bounds on speed, acceleration and yaw rate, stops, turns."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim import DriveConfig, SimConfig, Simulation
from lidarodom.sim.meshes import MATERIAL_ID
from lidarodom.sim.presets import _CURVY, _tiny_town
from lidarodom.sim.streets import TownConfig
from lidarodom.sim.vehicle import plan_trajectory, random_walk
from lidarodom.sim.world import build_world


@pytest.fixture(scope="module")
def town():
    return build_world(TownConfig(), seed=11)


@pytest.fixture(scope="module")
def long_drive(town):
    rng = np.random.default_rng(5)
    route = random_walk(town.network, 8, 6000.0, rng, areas=("A",), turn_weight=_CURVY.turn_weight)
    traj = plan_trajectory(town.network, route, _CURVY, rng)
    t = np.arange(0.0, traj.duration, 0.01)
    return traj, t, traj.sample(t)


@pytest.mark.slow
def test_speed_acceleration_and_yaw_rate_stay_in_bounds(long_drive):
    _, t, st = long_drive
    assert st["speed"].min() >= 0.0 and st["speed"].max() * 3.6 <= 50.0 + 1e-6
    accel = np.diff(st["speed"]) / np.diff(t)
    assert np.abs(accel).max() <= 3.0 + 1e-3
    yaw_rate = np.degrees(st["yaw_rate"])
    assert np.abs(yaw_rate).max() <= 30.0
    # Curve-rich: the training style spends real time in tight bends, both ways.
    assert np.mean(np.abs(yaw_rate) > 20.0) > 0.05
    assert yaw_rate.min() < -25.0 and yaw_rate.max() > 25.0
    assert st["speed"].max() * 3.6 > 40.0
    # The yaw rate is the derivative of the heading: compare over 0.1 s windows, as labels do.
    w = st["yaw_rate"]
    mean_w = np.convolve(0.5 * (w[1:] + w[:-1]), np.ones(10) / 10, "valid")[::10]
    d_yaw = (st["yaw"][10:] - st["yaw"][:-10])[::10] / 0.1
    np.testing.assert_allclose(d_yaw, mean_w, atol=np.radians(0.5))


def test_the_car_stops_now_and_then(long_drive):
    st = long_drive[2]
    still = st["speed"] < 0.01
    starts = np.flatnonzero(np.diff(still.astype(int)) == 1)
    assert len(starts) >= 3  # stop lines and traffic
    assert still.mean() < 0.4


def test_distance_is_the_integral_of_speed_through_stops_and_starts(long_drive):
    _, t, st = long_drive
    v = st["speed"]
    travelled = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    assert np.abs(travelled - (st["s"] - st["s"][0])).max() < 0.05
    # Window by window (0.1 s), as the labels are made: pulling away from a standstill included.
    d_s = np.diff(st["s"][::10]) / 0.1
    mean_v = np.diff(travelled[::10]) / 0.1
    assert np.abs(d_s - mean_v).max() < 0.01


def test_bends_down_to_about_ten_metres(long_drive):
    traj, _, _ = long_drive
    radius = 1.0 / np.maximum(np.abs(traj.kappa), 1e-9)
    assert 6.0 < radius.min() < 12.0


def test_areas_a_and_b_are_disjoint_and_different(town):
    net = town.network
    xa = net.xy[net.nodes_in("A"), 0]
    xb = net.xy[net.nodes_in("B"), 0]
    assert xa.max() < net.x_split < xb.min()
    one_way_a = [not tw for tw, area in zip(net.edge_two_way, net.edge_area) if area == "A"]
    assert np.mean(one_way_a) > 0.3
    assert all(tw for tw, area in zip(net.edge_two_way, net.edge_area) if area == "B")
    assert "roundabout" in [k for k, a in zip(net.node_kind, net.node_area) if a == "A"]
    assert "roundabout" in [k for k, a in zip(net.node_kind, net.node_area) if a == "B"]
    centroid_x = town.vertices[town.faces].mean(axis=1)[:, 0]
    doors = town.materials == MATERIAL_ID["door"]
    assert np.sum(doors & (centroid_x < net.x_split)) > 100 and np.sum(doors & (centroid_x > xb.min() - 20)) == 0
    halls = town.materials == MATERIAL_ID["concrete"]
    assert np.sum(halls & (centroid_x > net.x_split)) > np.sum(halls & (centroid_x < net.x_split))


@pytest.mark.slow
def test_training_stays_in_a_and_the_test_drive_goes_from_a_to_b():
    config = SimConfig(
        seed=2,
        town=_tiny_town(),
        drives=[
            DriveConfig(sequence="00", role="train", n_frames=1500, areas="A"),
            DriveConfig(sequence="01", role="test", n_frames=900, areas="AB", fraction_in_a=0.5),
        ],
    )
    sim = Simulation(config)
    assert set(sim.drives[0].frame_areas) == {"A"}
    areas = "".join(sim.drives[1].frame_areas)
    assert areas.startswith("A") and areas.endswith("B")
    assert "BA" not in areas  # once in B, it stays there
    assert 0.25 < areas.count("A") / len(areas) < 0.8


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow
def test_the_a_to_b_drive_takes_its_share_of_a_and_never_turns_on_the_spot(seed):
    # The demo's test drive once joined its walk in A to the link road by a U-turn
    # on the spot (radius ~1 m at 2 km/h), which no car can drive.
    config = SimConfig(
        seed=seed, drives=[DriveConfig(sequence="01", role="test", n_frames=600, areas="AB", fraction_in_a=0.4)]
    )
    drive = Simulation(config).drives[0]
    areas = "".join(drive.frame_areas)
    assert abs(areas.count("A") / len(areas) - 0.4) < 0.02
    t = np.arange(0.0, float(drive.frame_times[-1]), 0.01)
    st = drive.trajectory.sample(t)
    moving = st["speed"] > 0.3
    turning_radius = st["speed"][moving] / np.maximum(np.abs(st["yaw_rate"][moving]), 1e-9)
    assert turning_radius.min() > 4.5  # a passenger car turns no tighter than ~5 m


@pytest.mark.slow
def test_some_outer_streets_of_a_face_open_land_and_b_has_none(town):
    from lidarodom.sim.streets import AreaConfig

    closed = build_world(TownConfig(area_a=AreaConfig(open_outer_share=0.0)), seed=11)
    net = town.network

    def grass_in_a(world):
        centroid_x = world.vertices[world.faces].mean(axis=1)[:, 0]
        return np.sum((world.materials == MATERIAL_ID["grass"]) & (centroid_x < net.x_split - 60))

    assert grass_in_a(town) >= grass_in_a(closed) + 12 * 4  # a grass verge (one box) on at least 4 street sides
    assert town.n_triangles < closed.n_triangles  # fields instead of facades and parked cars

    def grass_in_b(world):
        centroid_x = world.vertices[world.faces].mean(axis=1)[:, 0]
        return np.sum((world.materials == MATERIAL_ID["grass"]) & (centroid_x > net.xy[net.link_nodes[-1], 0] + 30))

    assert grass_in_b(town) == grass_in_b(closed)  # B's outer streets still face more town (its details differ)
