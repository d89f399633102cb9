"""The bundled model outside its envelope, end to end on simulated scans: flagged, with a sigma that says so."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.predictor import Predictor
from lidarodom.sim import DriveConfig, DriveStyle, RoadConfig, SimConfig, Simulation
from lidarodom.sim.envelope import _style


def _highway_frames(kmh: tuple[float, float], n_frames: int, *, at_least_kmh: float):
    """``n_frames`` scans of a highway drive at ``kmh``, from the first second the car holds ``at_least_kmh``."""
    style = DriveStyle.model_validate({**_style("cruise").model_dump(), "street_speed_kmh": kmh})
    drive = DriveConfig(n_frames=1200, style=style, road=RoadConfig(kind="highway", max_grade=0.03))
    sim = Simulation(SimConfig(seed=3, drives=[drive]))
    fast = sim.drives[0].trajectory.sample(sim.drives[0].frame_times)["speed"] * 3.6 >= at_least_kmh
    start = next(i for i in range(len(fast)) if fast[i : i + 10].all())
    return [sim.render(0, k) for k in range(start, start + n_frames)]  # only these scans are cast


def _estimates(frames, *, honest: bool):
    predictor = Predictor.from_checkpoint("default")
    predictor.honest_sigma = honest
    if not honest:  # the head's own sigma: no registration to widen it either
        predictor.register = None
    return [e for e in predictor.predict_scans([f.points for f in frames], [f.time_s for f in frames]) if e]


@pytest.mark.slow
def test_pairs_at_200_km_h_are_flagged_and_their_sigma_widened():
    frames = _highway_frames((195.0, 205.0), 6, at_least_kmh=190.0)
    assert min(f.speed for f in frames) * 3.6 > 185.0
    honest, own = _estimates(frames, honest=True), _estimates(frames, honest=False)
    truth = np.array([0.5 * (a.speed + b.speed) for a, b in zip(frames, frames[1:])])
    miss = np.abs(np.array([e.speed for e in own]) - truth)
    assert np.all(miss > 5 * np.array([e.speed_sigma for e in own]))  # the head alone: confidently wrong
    assert np.mean([not e.valid for e in honest]) >= 0.8
    assert np.all([e.quality < VALID_QUALITY for e in honest[-3:]])
    widened = np.array([e.speed_sigma for e in honest]) / np.array([e.speed_sigma for e in own])
    assert np.median(widened) >= 2.0 and np.all(widened >= 1.0)
    # (the miss itself is not covered: at 5.5 m a scan the witness reads low as the network does;
    # the valid flag is what a consumer has here, docs/realtime.md)


@pytest.mark.slow
def test_a_20_hz_town_drive_is_read_at_its_own_period():
    """The bundled model (10 Hz training) on a 20 Hz drive: the speeds come back at 20 Hz, not halved."""
    from lidarodom.sim import make_preset

    cfg = make_preset("envelope", seed=5)
    town = next(d for d in cfg.drives if d.road is None and d.areas == "A")
    drive = town.model_copy(update={"n_frames": 160, "rotation_hz": 20.0, "mount": None, "lidar": None})
    frames = list(Simulation(cfg.model_copy(update={"drives": [drive]})).iter_frames())
    assert np.allclose(np.diff([f.time_s for f in frames]), 0.05)
    estimates = _estimates(frames, honest=True)
    assert len(estimates) == len(frames) - 1  # no pair taken for a gap at 20 Hz
    truth = np.array([[0.5 * (a.speed + b.speed), 0.5 * (a.yaw_rate + b.yaw_rate)] for a, b in zip(frames, frames[1:])])
    assert truth[:, 0].mean() * 3.6 > 15.0  # the car moves
    err = np.array([[e.speed, e.yaw_rate] for e in estimates]) - truth
    rms = np.sqrt(np.mean(err**2, axis=0)) * [3.6, np.degrees(1.0)]
    assert rms[0] <= 3.5 and rms[1] <= 2.5, rms  # 2.1-3.4 km/h on the benchmark's 20 Hz towns
    assert abs(err[:, 0].mean() * 3.6) <= 2.0  # read as 10 Hz it would be half the speed
    assert np.mean([e.valid for e in estimates]) >= 0.9
