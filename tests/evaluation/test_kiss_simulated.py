"""KISS-ICP on a simulated straight drive recovers the speed within 1 km/h.

The drive is the normal town generation (area A: facades, parked cars, trees,
lamps, traffic), driven with a style that keeps straight on at a constant
36 km/h, recorded from a moment when the route is straight.  A hand-made
analytic corridor is not enough: its ground rings alias from scan to scan and
KISS-ICP locks to zero motion; the town's structure is what ICP needs.
"""

from __future__ import annotations

import numpy as np
import pytest

SPEED_KMH = 36.0
START_UP = 2  # KISS-ICP's first registrations have no motion prior and a one-scan map


@pytest.fixture(scope="module")
def straight_drive():
    pytest.importorskip("embreex", reason="the simulator needs the [sim] extra")
    from lidarodom.sim import DriveConfig, DriveStyle, SimConfig, Simulation

    # No stops, almost never a turn, one target speed: with seed 3 the route is
    # straight from 18.2 s to 34.5 s; 50 frames from 18.5 s lie inside that stretch.
    style = DriveStyle(
        turn_weight=0.05, stop_probability=0.0, traffic_stops_per_km=0.0, street_speed_kmh=(SPEED_KMH, SPEED_KMH)
    )
    drive = DriveConfig(sequence="00", n_frames=50, areas="A", skip_s=18.5, style=style)
    sim = Simulation(SimConfig(seed=3, sensor="vlp16", drives=[drive]))
    return sim, [frame.points for frame in sim.iter_frames(0)]


def _true_mean_motion(drive):
    """Exact mean speed per transition (arc length over time) and the yaw rate at every scan."""
    state = drive.trajectory.sample(drive.frame_times)
    return np.diff(state["s"]) / np.diff(drive.frame_times), state["yaw_rate"], state["speed"]


@pytest.mark.slow
def test_the_simulated_window_is_a_straight_drive_at_constant_speed(straight_drive):
    sim, scans = straight_drive
    drive = sim.drives[0]
    mean_speed, yaw_rate_at_scans, speed_at_scans = _true_mean_motion(drive)
    assert set(drive.frame_areas) == {"A"}
    assert np.degrees(np.abs(yaw_rate_at_scans)).max() < 1.0, "the window is not straight any more"
    np.testing.assert_allclose(speed_at_scans * 3.6, SPEED_KMH, atol=0.05)
    np.testing.assert_allclose(mean_speed * 3.6, SPEED_KMH, atol=0.05)
    assert min(len(s) for s in scans) > 10_000  # a real town around the car, not an empty plain


@pytest.mark.slow
def test_kiss_icp_on_a_simulated_straight_drive_recovers_the_speed_within_1_kmh(straight_drive):
    pytest.importorskip("kiss_icp", reason="kiss-icp not installed (pip install 'lidarodom[baseline]')")
    from lidarodom.evaluation.baselines import kiss_icp_motion

    sim, scans = straight_drive
    drive = sim.drives[0]
    result = kiss_icp_motion(scans, drive.frame_times)
    mean_speed, _, _ = _true_mean_motion(drive)
    speed_err_kmh = (result.speed - mean_speed)[START_UP:] * 3.6
    yaw_err_degs = np.degrees(result.yaw_rate[START_UP:])  # the truth is 0 on this stretch
    assert result.speed.shape == mean_speed.shape
    assert np.sqrt(np.mean(speed_err_kmh**2)) < 1.0
    assert np.sqrt(np.mean(yaw_err_degs**2)) < 0.5
    # Not a lock to zero motion nor to the start-up estimate: every transition moves.
    assert np.all(result.speed[START_UP:] * 3.6 > SPEED_KMH - 3.0)
