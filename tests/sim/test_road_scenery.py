"""The scenery beside a road: off the paved surface, and the same for the same seed."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim.meshes import MATERIAL_ID
from lidarodom.sim.road_scenery import _Scene, dress_road
from lidarodom.sim.roads import RoadConfig, build_road


def _distance_to_scene_samples(scene: _Scene, xy: np.ndarray) -> np.ndarray:
    """Brute force (no binning): the distance of each point (N, 2) to the nearest of the scene's centreline samples."""
    centre = scene._cxy
    out = np.empty(len(xy))
    for a in range(0, len(xy), 2000):
        diff = xy[a : a + 2000, None, :] - centre[None]  # (n, samples, 2)
        out[a : a + 2000] = np.sqrt(np.min(np.einsum("nkj,nkj->nk", diff, diff), axis=1))
    return out


def test_the_binned_nearest_centreline_point_is_the_brute_force_one_within_reach():
    world = build_road(RoadConfig(kind="rural"), 2000.0, np.random.default_rng(4))  # a winding road
    scene = _Scene(world, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    s = rng.uniform(0.0, world.length, 3000)
    x, y, _, _ = world.at(s, rng.uniform(-130.0, 130.0, 3000))
    xy = np.c_[x, y]
    distance, along = scene.nearest(xy)
    exact = _distance_to_scene_samples(scene, xy)
    near = exact <= 130.0  # within the terrain's reach every answer is exact
    assert near.mean() > 0.9
    np.testing.assert_allclose(distance[near], exact[near], atol=1e-9)
    # the centreline point it names is at that distance
    cx, cy, _, _ = world.at(along[near])
    np.testing.assert_allclose(np.hypot(xy[near, 0] - cx, xy[near, 1] - cy), distance[near], atol=1e-6)
    assert np.all(distance[~near] >= exact[~near] - 1e-9)  # beyond it, never an underestimate


@pytest.mark.parametrize("kind", ["rural", "suburb"])
def test_houses_stand_clear_of_the_paved_surface(kind):
    world = build_road(RoadConfig(kind=kind), 1500.0, np.random.default_rng(4))
    facade = np.unique(world.faces[world.materials == MATERIAL_ID["facade"]])
    assert len(facade) > 0, "this road should have houses"
    distance = _distance_to_scene_samples(_Scene(world, np.random.default_rng(0)), world.vertices[facade, :2])
    assert distance.min() >= world.kind.paved + 1.0 - 1e-6


@pytest.mark.slow
def test_the_same_seed_gives_the_same_scenery_and_another_seed_another():
    def triangles(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        world = build_road(RoadConfig(kind="highway"), 1200.0, np.random.default_rng(seed))
        return dress_road(world, np.random.default_rng(seed + 100))

    first, again, other = triangles(1), triangles(1), triangles(2)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert first[0].shape != other[0].shape or not np.array_equal(first[0], other[0])
    # Every triangle has a material, and the terrain and the road surface are always there.
    assert len(first[2]) == len(first[1])
    assert {MATERIAL_ID["grass"], MATERIAL_ID["asphalt"]} <= set(np.unique(first[2]).tolist())


def test_a_car_park_layout_belongs_to_a_car_park_only():
    world = build_road(RoadConfig(kind="rural"), 600.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="car park"):
        dress_road(world, np.random.default_rng(0), carpark_layout=(3, 40.0, 16.0))
