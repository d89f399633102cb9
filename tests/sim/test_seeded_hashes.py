"""The seeded simulator is bit-for-bit reproducible: known sha256 of its scenery, scans and truth.

The digests were taken from the simulator before its meshes, arguments and modules were
reorganised; a refactor must leave every one unchanged (the same random draws, in the same
order, into the same arrays).  A change of numpy or embree that rounds differently shows
here first: then check that the change is that, and take the new digests.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from lidarodom.sim import DriveConfig, RoadConfig, SimConfig, Simulation, make_preset
from lidarodom.sim.roads import build_road
from lidarodom.sim.world import build_world


def digest(*arrays: np.ndarray) -> str:
    """sha256 over each array's dtype, shape and bytes, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


TOWN = "8a643ed65b3aa5d7ee430263e605d683b3a6393741d6cf714fc4b99c7048c940"
ROADS = {  # build_road(RoadConfig(kind, max_grade=0.04), 600 m, default_rng([5, 11]))
    "highway": "49612a8e4f94dbd1be523648e937d656fde521769188cde5c96d1babc0cee926",
    "rural": "2426c3b71df38863c17de6f3480892d40693c4f8364a2d1cd5654a0425190513",
    "avenue": "d04c4ff0da60eafe9b19b149db37422cece6af426ce7d485151ab567acd82a7f",
    "fields": "2d9deacaba71fd2e44b1c1a5e2d88b72d39089f272d871ab2535f462383792af",
    "suburb": "92f629553aac31a2133cdb81cb5fd80d3842e2f49ae6ca22a51ea55f25940fd1",
    "carpark": "bde36fd85967b8712eb22a0d6cc701990597670f1e5b518ebe0129959ee455d4",
}


@pytest.fixture(scope="module")
def tiny() -> Simulation:
    return Simulation(make_preset("tiny", seed=3))


@pytest.fixture(scope="module")
def on_roads() -> Simulation:
    drives = [
        DriveConfig(sequence="00", n_frames=3, road=RoadConfig(kind="suburb", parked_share=0.5)),
        DriveConfig(sequence="01", n_frames=3, road=RoadConfig(kind="highway", traffic_per_km=20.0)),
    ]
    return Simulation(SimConfig(seed=4, drives=drives))


def test_town_mesh_is_the_seeded_one():
    world = build_world(make_preset("tiny", seed=3).town, 7)
    assert len(world.faces) == 32184
    assert digest(world.vertices, world.faces, world.materials) == TOWN


@pytest.mark.parametrize("kind", sorted(ROADS))
def test_road_world_is_the_seeded_one(kind):
    road = build_road(RoadConfig(kind=kind, max_grade=0.04), 600.0, np.random.default_rng([5, 11]))
    assert digest(road.vertices, road.faces, road.materials, road.x, road.y, road.z, road.ego_offset) == ROADS[kind]


def test_town_scans_and_truth_are_the_seeded_ones(tiny):
    frames = [tiny.render(0, k) for k in range(3)]
    drive = tiny.drives[0]
    truth = np.array([[f.speed, f.yaw_rate] for f in frames])
    assert digest(*[f.points for f in frames]) == "1540ff2ab019ed046cde8127c17177f1083eaf5252f4297c9becfd33afc1aa11"
    assert digest(drive.frame_times, drive.T_world_lidar, truth) == (
        "938d36a71d7e14c49ed26c84e9c115929606078c82388eff4e080a5b9cd85aff"
    )
    boxes = drive.traffic.boxes_at(0.15, drive.T_world_lidar[0, :2, 3])
    assert len(boxes[0]) == 33
    assert digest(*boxes) == "bd7b647014d48214510dfa838ffc8ef4199ee34114e54a119a049ea2761114b1"


@pytest.mark.parametrize(
    ("index", "scenery", "scans", "truth", "boxes"),
    [
        (
            0,
            "2d07e40416f4fa4f86f0230c9aeeb0d7ee940c87ecb20532217b17d9ecfe1d6f",
            "70cf947764f8d2fbd728387eaf21e94e34ff75bc17c1ad1082ff4f7e628f9798",
            "d7a243eb169236a49d3a9c5250be73ed9e5fdee515ac439563688f94b6b8d0ff",
            "a88ebd852f67650341e657344c8917d040eb2c501e07c625b5bcb1a541929fde",
        ),
        (
            1,
            "68fb1f740e68626e5e9f37d396e8c2ca88adb2a0a5cf1b79c60a835041f1c949",
            "489a0883426f7c12d7afec832bfed3e87fa8ef5b8ce289959214a17920eed73b",
            "264e6ac87ecace380565239d2c0cc3c2bdb3295fa5d51f3dd3e8dbfa6cd23190",
            "dba5279a0e17e2f73150e6e995d078ae484c79a58866487b769a7e77eea7ebad",
        ),
    ],
)
def test_road_drives_are_the_seeded_ones(on_roads, index, scenery, scans, truth, boxes):
    drive = on_roads.drives[index]
    world = drive.world
    assert digest(world.vertices, world.faces, world.materials) == scenery
    assert digest(*[on_roads.render(index, k).points for k in range(3)]) == scans
    assert digest(drive.frame_times, drive.T_world_lidar) == truth
    assert digest(*drive.traffic.boxes_at(1.0, drive.T_world_lidar[0, :2, 3])) == boxes
