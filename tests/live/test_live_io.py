"""UDP receiver, pcap reader and replay over loopback: order, timing, bursts, prompt shutdown."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time

import pytest
from vlp16_packets import write_pcap

from lidarodom.live import (
    LivePipeline,
    PcapError,
    UdpReceiver,
    load_datagrams,
    read_pcap_udp,
    replay_datagrams,
    run_live,
)


def _receive(rx: UdpReceiver, n: int, timeout: float = 5.0) -> list[tuple[bytes, float]]:
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += rx.drain(timeout=0.05, max_items=10_000)
    return got


def test_pcap_round_trip_keeps_payloads_times_and_filters_the_port(tmp_path, drive):
    path = tmp_path / "drive.pcap"
    write_pcap(path, drive[:50])
    back = list(read_pcap_udp(path))
    assert [p for _, p in back] == [p for _, p in drive[:50]]
    assert [t for t, _ in back] == pytest.approx([t for t, _ in drive[:50]], abs=1e-6)
    assert list(read_pcap_udp(path, port=2369)) == []
    assert len(list(read_pcap_udp(path, port=None))) == 50


def test_pcap_errors_are_clear(tmp_path):
    (tmp_path / "ng.pcap").write_bytes(b"\x0a\x0d\x0d\x0a" + bytes(40))
    (tmp_path / "txt.pcap").write_bytes(b"hello, this is not a capture file")
    with pytest.raises(PcapError, match="pcapng"):
        load_datagrams(tmp_path / "ng.pcap")
    with pytest.raises(PcapError, match="not a pcap"):
        load_datagrams(tmp_path / "txt.pcap")


def test_replay_delivers_in_order_at_the_recorded_timing(drive):
    chunk = drive[:120]  # 0.16 s recorded
    with UdpReceiver("127.0.0.1", 0) as rx:
        stats = replay_datagrams(chunk, port=rx.port, rate=0.5)
        got = _receive(rx, len(chunk))
    assert [p for p, _ in got] == [p for _, p in chunk]
    span = chunk[-1][0] - chunk[0][0]
    assert stats.sent == len(chunk) and stats.elapsed_s == pytest.approx(span / 0.5, rel=0.3, abs=0.05)


def test_replay_stops_promptly_when_asked(drive):
    stop = threading.Event()
    threading.Timer(0.2, stop.set).start()
    t0 = time.monotonic()
    stats = replay_datagrams(drive, port=9, rate=0.01, loop=True, should_stop=stop.is_set)  # would take a minute
    assert time.monotonic() - t0 < 0.5 and stats.sent < len(drive)


def test_a_burst_overflows_the_queue_without_blocking_and_is_counted(drive):
    with UdpReceiver("127.0.0.1", 0, queue_size=100) as rx:
        t0 = time.monotonic()
        replay_datagrams(drive * 3, port=rx.port, rate=0)  # ~1400 packets as fast as possible
        time.sleep(0.3)  # the receiver thread keeps reading while nobody drains
        assert time.monotonic() - t0 < 3.0
        got = _receive(rx, 100, timeout=1.0)
        assert len(got) == 100
        assert rx.overflow > 0 and rx.overflow + len(got) <= rx.received <= len(drive) * 3


def test_receiver_closes_within_a_poll_interval():
    rx = UdpReceiver("127.0.0.1", 0, poll_s=0.05)
    t0 = time.monotonic()
    rx.close()
    assert time.monotonic() - t0 < 0.3 and not rx._thread.is_alive()


def test_run_live_over_loopback_with_a_burst_faster_than_real_time(drive, predictor):
    pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")
    pipeline = LivePipeline(predictor)
    estimates, stop = [], threading.Event()
    with UdpReceiver("127.0.0.1", 0) as rx:
        worker = threading.Thread(
            target=run_live, args=(pipeline, rx), kwargs={"emit": estimates.append, "should_stop": stop.is_set}
        )
        worker.start()
        replay_datagrams(drive, port=rx.port, rate=4.0)  # 4x real time
        deadline = time.monotonic() + 10
        while pipeline.status()["packets"]["received"] < rx.received and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.05)
        t0 = time.monotonic()
        stop.set()
        worker.join(2.0)
        assert not worker.is_alive() and time.monotonic() - t0 < 0.5
    status = pipeline.status()
    assert rx.overflow == 0 and status["packets"]["received"] == rx.received
    assert len(estimates) == status["scans"]["estimates"] >= 3


def test_receiver_reports_a_busy_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        # SO_REUSEADDR does not allow two UDP sockets on one port without SO_REUSEPORT
        with pytest.raises(OSError):
            UdpReceiver("127.0.0.1", port).close()


def _fails_with(args: list[str], message: str) -> None:
    from typer.testing import CliRunner

    from lidarodom.cli import app

    result = CliRunner().invoke(app, args, terminal_width=400)
    assert result.exit_code == 1, (args, result.output)
    assert message in " ".join(result.output.split()), (args, result.output)


def test_replay_fails_clearly_on_bad_files(tmp_path):
    (tmp_path / "empty.pcap").write_bytes(b"\xd4\xc3\xb2\xa1" + bytes(20))
    _fails_with(["replay", str(tmp_path / "empty.pcap")], "no UDP datagrams")
    _fails_with(["replay", str(tmp_path / "none.pcap")], "No such file")


def test_live_fails_clearly_on_bad_models(tmp_path):
    (tmp_path / "bad.onnx").write_bytes(b"not a graph")
    if importlib.util.find_spec("onnxruntime") is None:
        _fails_with(["live", str(tmp_path / "bad.onnx")], "pip install 'lidarodom[onnx]'")
        return
    _fails_with(["live", str(tmp_path / "bad.onnx")], "not an ONNX graph")
    _fails_with(["live", str(tmp_path / "none.onnx")], "no such ONNX file")
