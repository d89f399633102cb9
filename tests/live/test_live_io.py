"""UDP receiver, pcap reader and replay over loopback: order, pacing, bursts, shutdown.

No wall-clock bounds (they fail on a loaded machine): the replay's pacing runs on a
virtual clock, and shutdowns are asserted as "the thread ended", not how fast.
"""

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


class _VirtualClock:
    """``time`` for the replay module: sleeping advances the clock, and each send is stamped with it."""

    def __init__(self) -> None:
        self.now, self.sleeps, self.sent_at = 1000.0, [], []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


@pytest.fixture
def clock(monkeypatch):
    import lidarodom.live.replay as replay_module

    clock = _VirtualClock()
    monkeypatch.setattr(replay_module, "time", clock)
    real_sendto = socket.socket.sendto

    def sendto(sock, payload, address):  # a plain function: bound as a method of every socket
        clock.sent_at.append(clock.now)
        return real_sendto(sock, payload, address)

    monkeypatch.setattr(replay_module.socket.socket, "sendto", sendto)
    return clock


def test_replay_delivers_in_order_at_the_recorded_timing(drive, clock):
    chunk = drive[:120]  # 0.16 s recorded
    with UdpReceiver("127.0.0.1", 0) as rx:
        stats = replay_datagrams(chunk, port=rx.port, rate=0.5)
        got = _receive(rx, len(chunk))
    assert [p for p, _ in got] == [p for _, p in chunk]
    want = [1000.0 + (t - chunk[0][0]) / 0.5 for t, _ in chunk]  # recorded timing, half speed
    assert stats.sent == len(chunk) and clock.sent_at == pytest.approx(want, abs=1e-9)
    assert stats.elapsed_s == pytest.approx(want[-1] - 1000.0) and stats.late == 0
    assert max(clock.sleeps) <= 0.05, "sleeps in slices, so that a stop is noticed"


def test_replay_stops_when_asked(drive, clock):
    stats = replay_datagrams(drive, port=9, rate=0.01, loop=True, should_stop=lambda: clock.now >= 1000.2)
    assert 0 < stats.sent < len(drive), "stopped mid-way through a replay that would take a minute"
    assert clock.now < 1000.2 + 0.05 + 1e-9, "within one sleep slice of the request"


def test_a_burst_overflows_the_queue_without_blocking_and_is_counted(drive):
    with UdpReceiver("127.0.0.1", 0, queue_size=100) as rx:
        replay_datagrams(drive * 3, port=rx.port, rate=0)  # ~1400 packets as fast as possible: it returns
        time.sleep(0.3)  # the receiver thread keeps reading while nobody drains
        got = _receive(rx, 100, timeout=1.0)
        assert len(got) == 100
        assert rx.overflow > 0 and rx.overflow + len(got) <= rx.received <= len(drive) * 3


def test_receiver_close_ends_its_thread():
    rx = UdpReceiver("127.0.0.1", 0, poll_s=0.05)
    rx.close(timeout=30.0)  # the thread notices within poll_s; the join allows for a loaded machine
    assert not rx._thread.is_alive()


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
        stop.set()
        worker.join(30.0)
        assert not worker.is_alive()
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
