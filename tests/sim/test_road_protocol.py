"""The road scenery reads a road through a protocol (tests/test_architecture.py holds that it never
imports the road builder)."""

from __future__ import annotations

import numpy as np

from lidarodom.sim.roads import RoadConfig, build_road


def test_a_road_world_is_dressed_through_the_protocol():
    road = build_road(RoadConfig(kind="suburb"), 400.0, np.random.default_rng(0))
    assert len(road.faces) > 1000 and road.footprints, "houses were built and their footprints kept"
    assert road.faces.max() < len(road.vertices)
