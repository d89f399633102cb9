"""`lidarodom live` and `lidarodom replay` as processes: a clean exit on SIGINT/SIGTERM, end to end."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest
from live_helpers import free_port, replay_into_live, start_live, stop_process
from vlp16_packets import drive_packets, write_pcap

from lidarodom.inference.predictor import Predictor

pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_live_exits_cleanly_on_a_signal(onnx_model, tmp_path, sig):
    proc = start_live(onnx_model, free_port(), tmp_path)
    rc, _ = stop_process(proc, sig)  # no bound on the seconds: a loaded machine may take longer
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["packets"]["received"] == 0


def _offline(onnx_model, scans) -> np.ndarray:
    """The offline Predictor over decoded scans: (sensor time mod 1 h, km/h, deg/s) per estimate."""
    estimates = Predictor.from_onnx(onnx_model).predict_scans(
        [s.points[:, :3] for s in scans], [s.stamp.device for s in scans]
    )
    return np.array([[e.stamp % 3600, e.speed_kmh, e.yaw_rate_degs] for e in estimates if e is not None])


def _as_array(lines: list[dict]) -> np.ndarray:
    return np.array([[r["sensor_time"] % 3600, r["speed_kmh"], r["yaw_rate_degs"]] for r in lines])


def test_replayed_pcap_into_live_equals_the_offline_predictor(onnx_model, tmp_path):
    vd = pytest.importorskip("velodyne_decoder")
    pcap = tmp_path / "drive.pcap"
    write_pcap(pcap, drive_packets(12.2, speed=8.0))
    lines, summary = replay_into_live(onnx_model, pcap, tmp_path)
    assert summary["packets"]["dropped"] == 0 and summary["packets"]["lost"] == 0
    # offline: the same decoder over the same file, the same graph, one update per scan
    scans = list(vd.read_pcap(str(pcap), vd.Config(model=vd.Model.VLP16)))[:-1]  # the last is cut off
    want = _offline(onnx_model, scans)
    assert len(lines) == len(want) == len(scans) - 1 == 11
    np.testing.assert_allclose(_as_array(lines), want, atol=1e-5)


def test_simulated_drive_pcap_into_live_equals_the_offline_predictor(onnx_model, tmp_path):
    """The simulator's own pcap (its test drive): every revolution arrives, estimates match offline."""
    vd = pytest.importorskip("velodyne_decoder")
    pytest.importorskip("embreex", reason="needs the simulator's ray casting (extra 'sim')")
    import lidarodom.sim as sim
    from lidarodom.sim.pcap import DECODER_CUT_ANGLE_DEG, write_vlp16_pcap

    simulation = sim.Simulation(sim.make_preset("tiny", seed=3))
    frames = [simulation.render(1, k) for k in range(12)]  # drive 1: the test drive
    pcap = tmp_path / "sim.pcap"
    write_vlp16_pcap(pcap, [f.sweep for f in frames])
    lines, summary = replay_into_live(onnx_model, pcap, tmp_path, "--cut-angle", str(DECODER_CUT_ANGLE_DEG))
    assert summary["packets"]["dropped"] == summary["packets"]["lost"] == 0
    assert summary["scans"]["scans"] == len(frames) and summary["scans"]["partial_scans"] == 1
    config = vd.Config(model=vd.Model.VLP16)
    config.cut_angle = DECODER_CUT_ANGLE_DEG
    scans = list(vd.read_pcap(str(pcap), config))[1:]  # live drops the first revolution after a (re)start
    want = _offline(onnx_model, scans)
    assert len(lines) == len(want) == len(frames) - 2
    np.testing.assert_allclose(_as_array(lines), want, atol=1e-5)
    # the packets' clock (microseconds past the hour) is the simulated scan time; live takes the
    # hour from the host clock, the replay runs now
    np.testing.assert_allclose([r["sensor_time"] % 3600 for r in lines], [f.time_s for f in frames[2:]], atol=2e-3)
