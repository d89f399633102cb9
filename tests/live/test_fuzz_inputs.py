"""Property-based fuzzing (hypothesis) of the source readers and of ``live``'s packet path.

The only allowed outcomes on random and mutated input: a result, a clean error (the
project's error types, with a message), or a counted skip. Never another exception,
never a hang (every example has a deadline). Deterministic: ``derandomize=True``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from vlp16_packets import drive_packets, write_pcap

from lidarodom.live.packets import PacketGate, Verdict  # imported here: the first example must not pay for it
from lidarodom.sources.base import SourceError, read_number_column
from lidarodom.sources.kitti import _read_poses, read_kitti_bin, read_kitti_calib
from lidarodom.sources.libpcap import PcapError, iter_udp_datagrams

FUZZ = settings(
    max_examples=60,
    deadline=2000,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
PACKETS = drive_packets(1.2)  # a little more than one revolution of valid VLP-16 packets


def _clean(exc: BaseException, *types) -> None:
    assert isinstance(exc, types), f"{type(exc).__name__}: {exc}"
    assert str(exc).strip(), "an error must say what is wrong"


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    buf = bytearray(data)
    for pos, value in edits:
        if buf:
            buf[pos % len(buf)] = value
    return bytes(buf[:cut] if cut is not None else buf)


EDITS = st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 255)), max_size=12)
CUT = st.one_of(st.none(), st.integers(0, 1 << 20))


@pytest.fixture(scope="module")
def valid_pcap(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("fuzz") / "valid.pcap"
    write_pcap(path, PACKETS[:40])
    return path.read_bytes()


@FUZZ
@given(data=st.binary(max_size=4096))
def test_kitti_bin_random_bytes(tmp_path, data):
    path = tmp_path / "000000.bin"
    path.write_bytes(data)
    try:
        points = read_kitti_bin(path)
    except ValueError as exc:
        _clean(exc, ValueError)
        assert "000000.bin" in str(exc)
    else:
        assert points.shape == (len(data) // 16, 4)


@FUZZ
@given(text=st.text(alphabet="0123456789.-e, \n\tax", max_size=300))
def test_times_and_poses_and_calib_random_text(tmp_path, text):
    path = tmp_path / "times.txt"
    path.write_text(text)
    for reader in (read_number_column, _read_poses, read_kitti_calib):
        try:
            reader(Path(path))
        except SourceError as exc:
            _clean(exc, SourceError)
            assert "times.txt" in str(exc)


@FUZZ
@given(data=st.binary(max_size=2048))
def test_pcap_random_bytes(tmp_path, data):
    path = tmp_path / "random.pcap"
    path.write_bytes(data)
    try:
        list(iter_udp_datagrams(path))
    except PcapError as exc:
        _clean(exc, PcapError)


@FUZZ
@given(edits=EDITS, cut=CUT)
def test_pcap_mutated(tmp_path, valid_pcap, edits, cut):
    path = tmp_path / "mutated.pcap"
    path.write_bytes(_mutate(valid_pcap, edits, cut))
    try:
        for _k, _t, payload in iter_udp_datagrams(path):
            assert isinstance(payload, bytes)
    except PcapError as exc:
        _clean(exc, PcapError)
        assert "mutated.pcap" in str(exc)


@FUZZ
@given(data=st.binary(max_size=1500))
def test_pcd_random_bytes(tmp_path, data):
    pytest.importorskip("pypcd4")
    from lidarodom.sources.pcd import read_pcd

    path = tmp_path / "scan.pcd"
    path.write_bytes(b"# .PCD v0.7\n" + data)
    try:
        read_pcd(path)
    except SourceError as exc:
        _clean(exc, SourceError)
        assert "\n" not in str(exc) and "errors.pydantic.dev" not in str(exc)


@FUZZ
@given(
    payloads=st.lists(
        st.one_of(
            st.binary(max_size=1300),
            st.tuples(st.integers(0, len(PACKETS) - 1), EDITS).map(lambda a: _mutate(PACKETS[a[0]][1], a[1], None)),
        ),
        max_size=30,
    )
)
def test_packet_gate_counts_every_datagram(payloads):
    gate = PacketGate("vlp16")
    verdicts = [gate.check(p) for p in payloads]
    known = {Verdict.ACCEPT, Verdict.RESTART, Verdict.GARBAGE, Verdict.DUPLICATE, Verdict.REORDERED}
    assert set(verdicts) <= known
    c = gate.counters
    assert c.received == len(payloads) == c.accepted + c.dropped
    assert sum(c.garbage_reasons.values()) == c.garbage


@pytest.fixture(scope="module")
def pipeline():
    pytest.importorskip("velodyne_decoder")
    from live_helpers import make_predictor

    from lidarodom.live import LivePipeline

    return LivePipeline(make_predictor("torch"), sensor="vlp16")


@settings(max_examples=25, deadline=5000, derandomize=True, suppress_health_check=list(HealthCheck))
@given(
    order=st.permutations(list(range(60))),
    edits=st.lists(st.tuples(st.integers(0, 59), EDITS), max_size=6),
    junk=st.lists(st.binary(max_size=1300), max_size=5),
)
def test_pipeline_decode_path_never_raises(pipeline, order, edits, junk):
    """Shuffled, mutated and foreign datagrams through gate + decoder + predictor: counted, never raised."""
    payloads = [PACKETS[i][1] for i in order]
    for k, e in edits:
        payloads[k] = _mutate(payloads[k], e, None)
    before = pipeline.status()["packets"]["received"]
    for p in [*junk, *payloads]:
        pipeline.feed(p, arrival=0.0)
    status = pipeline.status()
    assert status["packets"]["received"] - before == len(payloads) + len(junk)
    assert np.isfinite(status["scans"]["errors"])
