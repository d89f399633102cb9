"""Drives never turn tighter than a car can: no U-turn on the spot where a route joins the next."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")

from lidarodom.sim import Simulation, make_preset  # noqa: E402


@pytest.mark.parametrize("seed", [0, 1])
def test_demo_drives_keep_a_car_turning_radius(seed):
    # Seed 0's test drive used to reverse on the spot (radius ~1 m at 2 km/h) where its
    # walk in A joined the shortest path to the link road.
    for drive in Simulation(make_preset("demo", seed=seed)).drives:
        t = np.arange(drive.frame_times[0], drive.frame_times[-1], 0.01)
        state = drive.trajectory.sample(t)
        turning = np.abs(state["yaw_rate"]) > np.radians(1.0)
        radius = state["speed"][turning] / np.abs(state["yaw_rate"][turning])
        assert radius.min() > 5.0, (drive.config.sequence, radius.min())
