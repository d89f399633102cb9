"""`live --view` (a Foxglove WebSocket) and `live --mcap` (ROS 2 messages recorded as it runs), with replayed packets.

The WebSocket client speaks the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1, or
foxglove.websocket.v1 for older servers): it waits for the server's channel advertisements,
subscribes, and collects the binary message frames
(opcode 1, subscription id, log time, payload).  Every wait is bounded; nothing asserts on
wall-clock time.
"""

from __future__ import annotations

import json
import signal
import socket
import struct
import threading
import time
from collections import defaultdict

import numpy as np
import pytest
from live_helpers import free_port, start_live, stop_process
from vlp16_packets import drive_packets, write_pcap

from lidarodom.inference.predictor import Estimate
from lidarodom.inference.uncertainty import INVALID_VARIANCE_FACTOR, ModelSigma
from lidarodom.live import LiveEstimate

TOPICS = ("/lidarodom/points", "/lidarodom/image", "/lidarodom/estimate")


class FoxgloveClient:
    """A minimal Foxglove WebSocket client on a thread: subscribes to ``topics``, collects their messages."""

    def __init__(self, url: str, topics=TOPICS, *, timeout_s: float = 60.0) -> None:
        self.url, self.topics, self.timeout_s = url, set(topics), timeout_s
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self.channels: dict[str, dict] = {}
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from websockets.sync.client import connect

        try:
            deadline = time.monotonic() + self.timeout_s
            ws = None
            while ws is None:  # the server may still be starting
                try:
                    ws = connect(self.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=5)
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            with ws:
                subs: dict[int, str] = {}
                while not self.stop.is_set() and time.monotonic() < deadline:
                    try:
                        frame = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg.get("op") == "advertise":
                            wanted = [c for c in msg["channels"] if c["topic"] in self.topics]
                            request = []
                            for c in wanted:
                                sid = len(subs) + 1
                                subs[sid] = c["topic"]
                                self.channels[c["topic"]] = c
                                request.append({"id": sid, "channelId": c["id"]})
                            if request:
                                ws.send(json.dumps({"op": "subscribe", "subscriptions": request}))
                            if set(self.channels) == self.topics:
                                self.subscribed.set()
                    elif frame[0] == 1:  # message data
                        sid, log_ns = struct.unpack_from("<IQ", frame, 1)
                        self.messages[subs[sid]].append((log_ns, bytes(frame[13:])))
        except BaseException as exc:  # surfaced by the test
            self.error = exc
            self.subscribed.set()

    def wait_for(self, n_each: int, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not all(len(self.messages[t]) >= n_each for t in self.topics):
            time.sleep(0.05)

    def close(self) -> None:
        self.stop.set()
        self._thread.join(10)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _item(k: int) -> LiveEstimate:
    est = Estimate(10.0 + k, 0.1, 100.0 + 0.1 * k, 0.001, 0.1)
    return LiveEstimate(est, 3_600_000.0 + 0.1 * k, 0.002, 500)


@pytest.mark.parametrize("quality, valid", [(0.2, False), (0.9, True), (None, True)])
def test_a_json_line_carries_quality_and_valid(quality, valid):
    from dataclasses import replace

    from lidarodom.live import estimate_record

    item = _item(0)
    item = replace(item, estimate=replace(item.estimate, quality=quality))
    line = json.loads(json.dumps(estimate_record(item, ModelSigma(1.0, 0.05, "validation_rms")), allow_nan=False))
    assert line["quality"] == quality and line["valid"] is valid
    assert line["speed_kmh_sigma"] == pytest.approx(3.6)  # the line's sigma is the estimate's; valid says the rest
    nan = replace(item, estimate=replace(item.estimate, quality=float("nan")))
    assert json.dumps(estimate_record(nan), allow_nan=False)  # a NaN quality: null, never NaN in the JSON
    assert estimate_record(nan)["quality"] is None and estimate_record(nan)["valid"] is False


def test_live_filtering_weighs_an_invalid_estimate_by_its_inflated_sigma():
    from dataclasses import replace

    from lidarodom.inference.motion_filter import MotionFilter
    from lidarodom.live import estimate_record

    sigma, motion_filter = ModelSigma(1.0, 0.05, "validation_rms"), MotionFilter()
    lines = []
    for k, (speed, quality) in enumerate([(10.0, 0.9), (10.0, 0.9), (30.0, 0.2), (10.0, None)]):
        item = _item(k)
        item = replace(item, estimate=replace(item.estimate, speed=speed, quality=quality))
        lines.append(estimate_record(item, sigma, motion_filter))
    assert [line["valid"] for line in lines] == [True, True, False, True]
    assert abs(lines[2]["speed_kmh_filtered"] - 36.0) < 0.1  # the invalid 108 km/h next to ignored


def test_the_view_serves_points_image_and_estimates_with_sigma_bands():
    pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
    pytest.importorskip("websockets", reason="the test client needs websockets")
    from lidarodom.live.view import LiveView

    rng = np.random.default_rng(0)
    points = rng.normal(0, 10, (500, 3)).astype(np.float32)
    image = rng.uniform(0, 1, (8, 300)).astype(np.float32)
    with LiveView("127.0.0.1", 0, sigma=ModelSigma(1.0, 0.05, "validation_rms")) as view:
        client = FoxgloveClient(view.url)
        try:
            assert client.subscribed.wait(30) and client.error is None, client.error
            for k in range(50):  # until the subscriptions have reached the server, then 3 more
                view.publish(_item(k), points, image)
                client.wait_for(3, timeout_s=0.1)
                if all(len(client.messages[t]) >= 3 for t in TOPICS):
                    break
        finally:
            client.close()
    assert client.error is None, client.error
    assert all(len(client.messages[t]) >= 3 for t in TOPICS), {t: len(m) for t, m in client.messages.items()}
    assert client.channels["/lidarodom/points"]["schemaName"] == "foxglove.PointCloud"
    assert client.channels["/lidarodom/image"]["schemaName"] == "foxglove.RawImage"
    log_ns, payload = client.messages["/lidarodom/estimate"][-1]
    record = json.loads(payload)
    assert log_ns == round(record["sensor_time"] * 1e9)
    assert record["speed_kmh_sigma"] == pytest.approx(3.6) and record["sigma_source"] == "validation_rms"
    assert record["quality"] is None and record["valid"] is True  # a hand-built estimate: no quality known
    assert record["speed_kmh_lower"] == pytest.approx(record["speed_kmh"] - 3.6)
    assert record["yaw_rate_degs_upper"] == pytest.approx(record["yaw_rate_degs"] + np.degrees(0.05))
    assert len(client.messages["/lidarodom/points"][-1][1]) >= points.nbytes  # x y z float32, and the header
    assert len(client.messages["/lidarodom/image"][-1][1]) >= 8 * 8 * 300  # mono8, each row 8 pixels high


def test_no_sigma_leaves_the_band_out_instead_of_drawing_nan():
    pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
    from lidarodom.live.view import LiveView

    with LiveView("127.0.0.1", 0) as view:
        record = view.estimate_record(_item(0))
        nan_sigma = view.estimate_record(
            LiveEstimate(Estimate(1.0, 0.0, 1.0, 0.0, 0.1, speed_sigma=float("nan"), yaw_rate_sigma=0.1), 1.0, 0, 1)
        )
    for r in (record, nan_sigma):
        assert r["speed_kmh_sigma"] is None and r["speed_kmh_upper"] is None and r["sigma_source"] is None
        json.dumps(r, allow_nan=False)  # valid JSON: no NaN


@pytest.mark.parametrize("quality, valid", [(0.2, False), (0.9, True), (None, True), (float("nan"), False)])
def test_the_views_estimate_message_carries_quality_and_valid(quality, valid):
    pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
    from dataclasses import replace

    from lidarodom.live.view import ESTIMATE_SCHEMA, LiveView

    assert ESTIMATE_SCHEMA["properties"]["quality"] == {"type": ["number", "null"]}
    assert ESTIMATE_SCHEMA["properties"]["valid"] == {"type": "boolean"}
    item = _item(0)
    with LiveView("127.0.0.1", 0, sigma=ModelSigma(1.0, 0.05, "validation_rms")) as view:
        record = view.estimate_record(replace(item, estimate=replace(item.estimate, quality=quality)))
    assert record["valid"] is valid
    assert record["quality"] == (None if quality is None or quality != quality else quality)
    assert set(record) <= set(ESTIMATE_SCHEMA["properties"])  # every field in the schema
    assert record["speed_kmh_sigma"] == pytest.approx(3.6)  # the band is the estimate's sigma, not inflated
    json.dumps(record, allow_nan=False)


@pytest.mark.slow
def test_live_view_and_mcap_on_replayed_packets(onnx_model, tmp_path):
    """`live --view --mcap`: a WebSocket client gets every channel; the MCAP holds one message per JSON line."""
    pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra (velodyne-decoder)")
    pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
    pytest.importorskip("websockets", reason="the test client needs websockets")
    mcap_ros2_reader = pytest.importorskip("mcap_ros2.reader", reason="needs the 'ros' extra")
    from lidarodom.live import load_datagrams, replay_datagrams

    pcap = tmp_path / "drive.pcap"
    write_pcap(pcap, drive_packets(12.2, speed=8.0))
    port, view_port, mcap = free_port(), _free_tcp_port(), tmp_path / "live.mcap"
    # --no-refine: the outputs are under test, and a registration per scan (40-70 ms here) would make a
    # loaded machine lag the 2x replay, so that SIGINT comes before the last scans are written
    args = ["--view", "--view-port", str(view_port), "--mcap", str(mcap), "--sigma-speed-kmh", "2", "--no-refine"]
    live = start_live(onnx_model, port, tmp_path, "--status-every", "0", *args, "--sigma-yaw-degs", "1.5")
    client = FoxgloveClient(f"ws://127.0.0.1:{view_port}")
    try:
        assert client.subscribed.wait(60) and client.error is None, client.error
        time.sleep(0.3)  # the subscription travels to the server before the first scan
        replay_datagrams(load_datagrams(pcap), port=port, rate=2.0)
        client.wait_for(5)
    finally:
        client.close()
        rc, _ = stop_process(live, signal.SIGINT)
    assert rc == 0 and client.error is None, client.error
    lines = [json.loads(line) for line in (tmp_path / "est.jsonl").read_text().splitlines()]
    assert len(lines) == 11
    for line in lines:  # quality as the predictor gives it (None until it does); valid consistent with it
        assert line["valid"] is (line["quality"] is None or line["quality"] >= 0.5)
    estimates = [json.loads(p) for _, p in client.messages["/lidarodom/estimate"]]
    assert all(e["valid"] is (e["quality"] is None or e["quality"] >= 0.5) for e in estimates)
    assert all(len(client.messages[t]) >= 5 for t in TOPICS), {t: len(m) for t, m in client.messages.items()}
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["mcap"]["written"] == len(lines) and summary["view"]["published"] == len(lines)
    bag = tmp_path / "live"  # --mcap live.mcap: the rosbag2 folder live/ holding live.mcap
    assert summary["mcap"]["path"] == str(bag) and (bag / "metadata.yaml").is_file()

    messages = list(mcap_ros2_reader.read_ros2_messages(str(bag / "live.mcap")))
    twists = [m for m in messages if m.channel.topic == "/lidarodom/twist"]
    odoms = [m for m in messages if m.channel.topic == "/lidarodom/odometry"]
    assert len(twists) == len(lines)
    assert len(odoms) == len(twists)
    for line, m, odom in zip(lines, twists, odoms):
        msg = m.ros_msg
        assert msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 == pytest.approx(line["sensor_time"], abs=1e-6)
        assert msg.twist.twist.linear.x * 3.6 == pytest.approx(line["speed_kmh"], abs=1e-5)
        assert np.degrees(msg.twist.twist.angular.z) == pytest.approx(line["yaw_rate_degs"], abs=1e-5)
        factor = 1.0 if line["valid"] else INVALID_VARIANCE_FACTOR  # the covariance carries the flag
        assert msg.twist.covariance[0] == pytest.approx((line["speed_kmh_sigma"] / 3.6) ** 2 * factor, rel=1e-4)
        assert list(odom.ros_msg.twist.covariance) == list(msg.twist.covariance)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith((".live.", "live.partial"))]  # no temporary left


@pytest.mark.slow
def test_live_mcap_without_a_sigma_is_refused_before_it_listens(onnx_model, tmp_path):
    from typer.testing import CliRunner

    from lidarodom.cli import app

    result = CliRunner().invoke(app, ["live", str(onnx_model), "--port", "0", "--mcap", str(tmp_path / "x.mcap")])
    assert result.exit_code == 1 and "no validation RMS" in result.output
    result = CliRunner().invoke(
        app, ["live", str(onnx_model), "--port", "0", "--mcap", str(tmp_path / "x.mcap"), "--frame-id", "my car"]
    )
    assert result.exit_code == 1 and "not a tf2 frame id" in result.output
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x").exists()
    assert not list(tmp_path.iterdir())  # no bag folder, no x.partial, no temporary


@pytest.mark.parametrize("force", [False, True])
def test_live_mcap_refuses_a_folder_in_the_way_before_the_model_loads(tmp_path, force):
    from typer.testing import CliRunner

    from lidarodom.cli import app

    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("a user's folder")
    model = tmp_path / "never-read.pt"  # the check comes first: no model is loaded, so none is needed
    argv = ["live", str(model), "--port", "0", "--mcap", str(tmp_path / "x.mcap"), "--sigma-speed-kmh", "2"]
    result = CliRunner().invoke(app, [*argv, "--sigma-yaw-degs", "1", *(["--force"] if force else [])])
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert f"its rosbag2 folder {tmp_path / 'x'} exists" in text and "never-read.pt" not in text
    assert ("not a bag lidarodom wrote" in text) is force  # --force replaces only a bag lidarodom wrote
    assert (tmp_path / "x" / "notes.txt").read_text() == "a user's folder"


def test_live_mcap_refuses_a_crashed_recording_and_says_how_to_recover_it(tmp_path):
    from typer.testing import CliRunner

    from lidarodom.cli import app

    (tmp_path / "x.partial").mkdir()
    (tmp_path / "x.partial" / "x.mcap").write_bytes(b"\x89MCAP0\r\n")  # what kill -9 leaves, cut short
    argv = ["live", str(tmp_path / "never-read.pt"), "--port", "0", "--mcap", str(tmp_path / "x.mcap")]
    result = CliRunner().invoke(app, [*argv, "--sigma-speed-kmh", "2", "--sigma-yaw-degs", "1"])
    assert result.exit_code == 1, result.output
    text = " ".join(result.output.split())
    assert "did not finish" in text and "recover_bag(" in text and "--force" in text
    assert (tmp_path / "x.partial" / "x.mcap").read_bytes() == b"\x89MCAP0\r\n"  # left as it is
    assert not (tmp_path / "x").exists()


def test_a_failed_recording_names_the_partial_folder_and_recover_bag(tmp_path):
    from types import SimpleNamespace

    from lidarodom.live.session import _recording_failed

    kept = SimpleNamespace(kept_partial=tmp_path / "d.partial", written=3, bag=tmp_path / "d")
    message = _recording_failed(tmp_path / "d.mcap", kept, OSError("disk full"))
    assert f"recover_bag('{tmp_path / 'd.partial'}')" in message and str(tmp_path / "d") in message
    assert "3 estimates" in message and "disk full" in message
    empty = SimpleNamespace(kept_partial=None, written=0, bag=tmp_path / "d")
    assert "no bag written" in _recording_failed(tmp_path / "d.mcap", empty, OSError("disk full"))
