"""`lidarodom live` and `lidarodom replay` as processes: SIGINT/SIGTERM within a second, end to end."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from vlp16_packets import drive_packets, write_pcap

from lidarodom.infer import Predictor

pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_live(model, port: int, tmp_path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lidarodom", "live", str(model), "--host", "127.0.0.1", "--port", str(port),
         "--out", str(tmp_path / "est.jsonl"), "--summary", str(tmp_path / "summary.json"), *extra],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # model loading takes a few seconds on a busy machine
        line = proc.stderr.readline()
        if "listening on" in line or not line:
            break
    if proc.poll() is not None or "listening on" not in line:
        proc.kill()
        rest = proc.communicate(timeout=10)[1]
        pytest.fail(f"live did not start: {line}{rest}")
    return proc


def _stop(proc: subprocess.Popen, sig: int) -> tuple[int, float]:
    """Signal the process; its exit code and the seconds it took to exit."""
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=10)
    finally:
        proc.stderr.close()
    return rc, time.monotonic() - t0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_live_exits_cleanly_within_a_second_on_a_signal(onnx_model, tmp_path, sig):
    proc = _start_live(onnx_model, _free_port(), tmp_path)
    rc, elapsed = _stop(proc, sig)
    assert rc == 0 and elapsed < 1.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["packets"]["received"] == 0


def test_replayed_pcap_into_live_equals_the_offline_predictor(onnx_model, tmp_path):
    vd = pytest.importorskip("velodyne_decoder")
    pcap = tmp_path / "drive.pcap"
    write_pcap(pcap, drive_packets(12.2, speed=8.0))
    port = _free_port()
    live = _start_live(onnx_model, port, tmp_path, "--status-every", "0.5")
    replay = subprocess.run([sys.executable, "-m", "lidarodom", "replay", str(pcap), "--port", str(port),
                             "--rate", "2.0"], capture_output=True, text=True, timeout=120, check=False)
    assert replay.returncode == 0, replay.stderr
    time.sleep(0.5)
    assert _stop(live, signal.SIGINT)[0] == 0
    lines = [json.loads(line) for line in (tmp_path / "est.jsonl").read_text().splitlines()]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["packets"]["dropped"] == 0 and summary["packets"]["lost"] == 0

    # offline: the same decoder over the same file, the same graph, one update per scan
    scans = list(vd.read_pcap(str(pcap), vd.Config(model=vd.Model.VLP16)))[:-1]  # the last is cut off
    offline = Predictor.from_onnx(onnx_model).predict_scans([s.points[:, :3] for s in scans],
                                                            [s.stamp.device for s in scans])
    offline = [e for e in offline if e is not None]
    assert len(lines) == len(offline) == len(scans) - 1 == 11
    got = np.array([[r["sensor_time"] % 3600, r["speed_kmh"], r["yaw_rate_dps"]] for r in lines])
    want = np.array([[e.stamp % 3600, e.speed_kmh, e.yaw_rate_dps] for e in offline])
    np.testing.assert_allclose(got, want, atol=1e-5)
