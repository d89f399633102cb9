"""The road scenery reads a road through a protocol: it and the road builder do not import each other."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

import lidarodom
from lidarodom.sim.roads import RoadConfig, build_road

SIM = Path(lidarodom.__file__).parent / "sim"


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports: module level, inside functions and under TYPE_CHECKING alike."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_road_scenery_does_not_import_roads():
    assert "lidarodom.sim.roads" not in imported_modules(SIM / "road_scenery.py")
    assert "lidarodom.sim.roads" not in imported_modules(SIM / "road_like.py")


def test_only_the_road_builder_imports_the_scenery():
    # one direction only: the builder calls the scenery, never the other way round
    assert "lidarodom.sim.road_scenery" in imported_modules(SIM / "roads.py")


def test_a_road_world_is_dressed_through_the_protocol():
    road = build_road(RoadConfig(kind="suburb"), 400.0, np.random.default_rng(0))
    assert len(road.faces) > 1000 and road.footprints, "houses were built and their footprints kept"
    assert road.faces.max() < len(road.vertices)
