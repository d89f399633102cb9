"""Speeds to 150 km/h and beyond, and the ``envelope`` preset (0-150 km/h at 5, 10 and 20 Hz)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from lidarodom.sensors import VLP16, get_sensor
from lidarodom.sim import DriveConfig, DriveStyle, RoadConfig, SimConfig, make_preset
from lidarodom.sim.envelope import RATES_HZ, _style
from lidarodom.sim.lidar import sensor_at_rate
from lidarodom.sim.simulate import plan_drive

KMH = 3.6


def _plan(cfg: SimConfig, index: int):
    """Plan drive ``index`` of a road-only configuration (no rendering, no ray caster)."""
    d = cfg.drives[index]
    return plan_drive(None, d, cfg, index, sensor_at_rate(get_sensor(d.sensor or cfg.sensor), d.rotation_hz))


def _highway(style: DriveStyle, n_frames: int, skip_s: float, seed: int = 1) -> SimConfig:
    road = RoadConfig(kind="highway", max_grade=0.03)
    return SimConfig(seed=seed, drives=[DriveConfig(n_frames=n_frames, skip_s=skip_s, style=style, road=road)])


def test_street_speeds_are_checked():
    assert DriveStyle(street_speed_kmh=(195.0, 205.0)).street_speed_kmh == (195.0, 205.0)
    for bad in ((0.0, 50.0), (60.0, 50.0), (100.0, 300.0), (float("nan"), 50.0)):
        with pytest.raises(ValidationError, match="street_speed_kmh"):
            DriveStyle(street_speed_kmh=bad)


def test_a_short_highway_drive_records_at_130_km_h_and_more():
    # The envelope preset's cruise style, recorded from 25 s on (the car is up to speed by then).
    drive = _plan(_highway(_style("cruise"), 100, 25.0), 0)
    labels = drive.trajectory.sample(drive.frame_times)["speed"] * KMH  # each frame's true speed
    assert labels.max() >= 130.0 and np.median(labels) >= 125.0, labels
    assert drive.instruments.speed_true.max() * KMH <= 150.5  # within the targets


@pytest.mark.slow
def test_a_200_km_h_drive_for_pairs_far_outside_the_envelope():
    style = DriveStyle.model_validate({**_style("cruise").model_dump(), "street_speed_kmh": (195.0, 205.0)})
    cfg = _highway(style, 300, 30.0)
    drive = _plan(cfg, 0)
    speed = drive.trajectory.sample(drive.instruments.t)["speed"] * KMH
    assert speed.max() >= 190.0 and speed.max() <= 205.5
    assert np.mean(speed >= 150.0) > 0.5
    assert drive.world.length > drive.distance_m + 300.0  # the road's length followed the speed


def test_the_envelope_preset_covers_every_rate_in_training_and_validation():
    for seed in (0, 1, 2):
        cfg = make_preset("envelope", seed=seed)
        assert cfg.preset == "envelope" and cfg.sensor == "vlp16"
        assert make_preset("envelope", seed=seed) == cfg  # same seed, same drives
        assert {d.role for d in cfg.drives} == {"train", "val"}
        n = sum(d.n_frames for d in cfg.drives)
        assert 12_000 <= n <= 16_000
        assert 0.12 <= sum(d.n_frames for d in cfg.drives if d.role == "val") / n <= 0.18

        def scene(d):
            return d.road.kind if d.road is not None else d.areas

        train = [d for d in cfg.drives if d.role == "train"]
        kinds = {scene(d) for d in train}
        assert kinds == {"highway", "rural", "fields", "avenue", "suburb", "A", "B"}
        assert {(scene(d), d.rotation_hz) for d in train} == {(k, r) for k in kinds for r in RATES_HZ}
        val = [d for d in cfg.drives if d.role == "val"]
        fast = {d.rotation_hz for d in val if d.style.street_speed_kmh[1] >= 110.0}
        slow = {d.rotation_hz for d in val if d.style.street_speed_kmh[1] <= 50.0}
        assert fast == slow == set(RATES_HZ)  # a fast and a slow validation drive at every rate
        assert max(d.style.street_speed_kmh[1] for d in cfg.drives) == 150.0
        assert min(d.style.street_speed_kmh[0] for d in cfg.drives) <= 30.0
        assert all(d.mount is not None and d.lidar is not None and d.sensor is None for d in cfg.drives)
        assert all(1.4 <= d.mount.height_m <= 2.2 for d in cfg.drives)
    orders = {tuple(d.rotation_hz for d in make_preset("envelope", seed=s).drives) for s in range(4)}
    assert len(orders) > 1  # the rates are drawn per seed
    other = make_preset("envelope", seed=0, sensor="hdl64e")
    assert other.sensor == "hdl64e" and [d.rotation_hz for d in other.drives] == [
        d.rotation_hz for d in make_preset("envelope", seed=0).drives
    ]


@pytest.mark.slow
def test_the_envelope_highways_are_planned_to_150_km_h():
    cfg = make_preset("envelope", seed=0)
    tops = []
    for i, d in enumerate(cfg.drives):
        if d.road is None or d.road.kind != "highway":
            continue
        drive = _plan(cfg, i)
        assert drive.sensor.rotation_hz == d.rotation_hz and drive.sensor.name == VLP16.name
        labels = drive.trajectory.sample(drive.frame_times)["speed"] * KMH
        tops.append(labels.max())
        if d.style.street_speed_kmh[0] >= 130.0:  # recorded at cruise, from the first frame on
            assert labels.min() >= 100.0 and labels.max() >= 140.0, (d.sequence, labels.min(), labels.max())
    assert len(tops) == 5 and max(tops) >= 145.0, tops
