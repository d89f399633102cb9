"""The sensor-randomised wide preset streams into one store, and a model trained on several sensors
may be evaluated on a sensor it never saw (a warning, not an error)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("embreex", reason="the simulator needs the 'sim' extra")


@pytest.mark.slow
def test_the_wide_preset_streams_into_one_store_with_its_sensors(tmp_path):
    from lidarodom import open_store
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    cfg = make_preset("wide", seed=0)
    cfg = cfg.model_copy(update={"drives": [d.model_copy(update={"n_frames": 3}) for d in cfg.drives[:3]]})
    _, reports = stream_to_store(Simulation(cfg), tmp_path / "wide.store")
    assert [r.status for r in reports] == ["built"] * 3
    store = open_store(tmp_path / "wide.store")
    assert len(store.sensors) == 3 and [s.sensor for s in store.sequences] == [d.sensor for d in cfg.drives[:3]]


def test_sensor_check_refuses_single_sensor_models_and_warns_for_randomised_ones(tmp_path):
    from lidarodom.evaluation.run import check_sensors
    from lidarodom.sensors import SensorMismatchError

    store = SimpleNamespace(sensors=["hdl64e"], root=tmp_path)
    with pytest.raises(SensorMismatchError, match="--any-sensor"):
        check_sensors(SimpleNamespace(sensors=["vlp16"]), store)
    warnings = check_sensors(SimpleNamespace(sensors=["vlp16", "vlp32c", "os1-64"]), store)
    assert len(warnings) == 1 and "never saw" in warnings[0] and "hdl64e" in warnings[0]
    assert check_sensors(SimpleNamespace(sensors=["hdl64e", "vlp16"]), store) == []
