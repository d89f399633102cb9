"""The named presets: what each promises about its drives."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim import PRESETS, Simulation, make_preset
from lidarodom.sim.presets import _WIDE_DRIVES


def test_every_named_preset_builds_and_an_unknown_one_is_refused():
    for name in PRESETS:
        assert make_preset(name, seed=3).preset == name
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        make_preset("nope")


def test_scenes_are_new_kinds_of_road_with_the_towns_sensor_and_mount():
    cfg = make_preset("scenes", seed=0)
    assert {d.road.kind for d in cfg.drives} == {"suburb", "fields", "rural", "carpark"}
    wide_test_scenes = {scene for _, role, _, scene, _, _ in _WIDE_DRIVES if role == "test"}
    assert not {d.road.kind for d in cfg.drives} & wide_test_scenes  # the avenue stays a test scene
    assert {d.role for d in cfg.drives} == {"train"}
    assert cfg.sensor == "vlp16" and all(d.sensor is None and d.mount is None for d in cfg.drives)
    assert make_preset("scenes", seed=0, sensor="hdl64e").sensor == "hdl64e"


@pytest.mark.slow
def test_scenes_drive_at_town_speeds():
    sim = Simulation(make_preset("scenes", seed=1))  # plans the roads and drives, renders nothing
    for d in sim.drives:
        speed = d.instruments.speed_true * 3.6
        assert speed.max() <= 62.0, d.config.sequence  # within the town model's envelope
        assert np.mean(speed > 5.0) > 0.5, d.config.sequence  # mostly moving
    carpark = next(d for d in sim.drives if d.scene == "carpark")
    v, w = (carpark.trajectory.sample(carpark.instruments.t)[k] for k in ("speed", "yaw_rate"))
    assert np.any((v > 1.0) & (np.abs(w) > np.radians(12)))  # its U-turns at walking pace
