"""Fixtures for the simulator tests: the tiny preset, written once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from lidarodom.sim import Simulation, make_preset, write_kitti_dataset


@pytest.fixture(scope="session")
def tiny_sim() -> Simulation:
    return Simulation(make_preset("tiny", seed=3))


@pytest.fixture(scope="session")
def tiny_out(tmp_path_factory, tiny_sim) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("sim_tiny")
    manifest = write_kitti_dataset(tiny_sim, out, pcap=True)
    return out, manifest
