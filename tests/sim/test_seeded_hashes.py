"""The seeded simulator is reproducible: known fingerprints of its scenery, scans and truth.

The fingerprints (tests/sim/seeded_fingerprints.json: per array its size, sum, sum of absolute
values and a position-weighted sum) were taken from the simulator before its meshes, arguments
and modules were reorganised; a refactor must leave them unchanged (the same random draws, in the
same order, into the same arrays).  They are compared within a tolerance, not bit for bit: numpy's
vectorised trigonometry and embree's ray kernels round differently on another CPU (AVX2 against
AVX-512), by an ulp in a mesh and by a grazing ray that hits or misses in a scan, while a changed
draw moves them by orders of magnitude more.  A change that fails here: check that it is only
rounding before taking new values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lidarodom.sim import DriveConfig, RoadConfig, SimConfig, Simulation, make_preset
from lidarodom.sim.roads import build_road
from lidarodom.sim.world import build_world

KNOWN = json.loads((Path(__file__).parent / "seeded_fingerprints.json").read_text())
MESH_REL = 1e-9  # numpy float64 arithmetic: an ulp here and there
SCAN_REL = 1e-4  # embree float32 rays: a grazing ray may hit on one CPU and miss on another


def fingerprint(*arrays) -> list[list[float]]:
    """Per array: size, sum, sum of |values| and a position-weighted sum (a reordering changes it)."""
    out = []
    for a in arrays:
        a = np.asarray(a, dtype=np.float64).ravel()
        weights = np.linspace(1.0, 2.0, a.size) if a.size else a
        out.append([a.size, float(a.sum()), float(np.abs(a).sum()), float((a * weights).sum())])
    return out


def assert_known(name: str, *arrays, rel: float = MESH_REL) -> None:
    for got, want in zip(fingerprint(*arrays), KNOWN[name], strict=True):
        size, scale = want[0], max(want[2], 1.0)  # tolerances relative to the sum of |values|
        assert abs(got[0] - size) <= (0 if rel == MESH_REL else max(2, 1e-3 * size)), (name, got, want)
        for g, w in zip(got[1:], want[1:], strict=True):
            assert abs(g - w) <= rel * scale * 2, (name, got, want)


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
    assert_known("town", world.vertices, world.faces, world.materials)


@pytest.mark.parametrize("kind", ["avenue", "carpark", "fields", "highway", "rural", "suburb"])
def test_road_world_is_the_seeded_one(kind):
    road = build_road(RoadConfig(kind=kind, max_grade=0.04), 600.0, np.random.default_rng([5, 11]))
    arrays = (road.vertices, road.faces, road.materials, road.x, road.y, road.z, [road.ego_offset])
    assert_known(f"road_{kind}", *arrays)


def test_town_scans_and_truth_are_the_seeded_ones(tiny):
    frames = [tiny.render(0, k) for k in range(3)]
    drive = tiny.drives[0]
    assert_known("tiny_scans", *[f.points for f in frames], rel=SCAN_REL)
    truth = np.array([[f.speed, f.yaw_rate] for f in frames])
    assert_known("tiny_truth", drive.frame_times, drive.T_world_lidar, truth)
    boxes = drive.traffic.boxes_at(0.15, drive.T_world_lidar[0, :2, 3])
    assert len(boxes[0]) == 33
    assert_known("tiny_boxes", *boxes)


@pytest.mark.parametrize("index", [0, 1])
def test_road_drives_are_the_seeded_ones(on_roads, index):
    drive = on_roads.drives[index]
    world = drive.world
    assert_known(f"drive{index}_scenery", world.vertices, world.faces, world.materials)
    assert_known(f"drive{index}_scans", *[on_roads.render(index, k).points for k in range(3)], rel=SCAN_REL)
    assert_known(f"drive{index}_truth", drive.frame_times, drive.T_world_lidar)
    assert_known(f"drive{index}_boxes", *drive.traffic.boxes_at(1.0, drive.T_world_lidar[0, :2, 3]))
