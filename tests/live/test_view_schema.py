"""The live view as a Foxglove client sees it: a named JSON schema; the subprotocols served, old and new.

A client offering only ``foxglove.websocket.v1`` is served through the relay in front of the
SDK server (:mod:`lidarodom.live.view_relay`); the messages it gets are those of the
ws-protocol v1 spec: ``serverInfo``, ``advertise`` with inline schemas, and binary message data
(opcode 1, subscription id, log time, payload).  Every wait has a deadline; nothing asserts on
wall-clock time.
"""

from __future__ import annotations

import json
import socket
import struct
import threading
import time

import pytest

pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
pytest.importorskip("websockets", reason="the test client needs websockets")

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from lidarodom.inference.predictor import Estimate
from lidarodom.live import LiveEstimate
from lidarodom.live.view import ESTIMATE_SCHEMA, ESTIMATE_SCHEMA_NAME, LiveView
from lidarodom.live.view_relay import HEAD_LIMIT, SubprotocolRelay, rewrite_request_head

OLD, SDK = "foxglove.websocket.v1", "foxglove.sdk.v1"


def _item(k: int) -> LiveEstimate:
    return LiveEstimate(Estimate(10.0 + k, 0.1, 100.0 + 0.1 * k, 0.001, 0.1), 3_600_000.0 + 0.1 * k, 0.002, 500)


def _greeting(ws) -> tuple[dict, dict[str, dict]]:
    """The ``serverInfo`` a new client gets, then the channels advertised to it, by topic."""
    info, channels = None, {}
    for _ in range(10):  # serverInfo, then advertise
        message = json.loads(ws.recv(timeout=5))
        if message.get("op") == "serverInfo":
            info = message
        elif message.get("op") == "advertise":
            channels.update({c["topic"]: c for c in message["channels"]})
            if "/lidarodom/estimate" in channels:
                break
    assert info is not None and channels, (info, channels)
    return info, channels


def _advertised(url: str, subprotocols: list[str], expected: str = SDK) -> dict[str, dict]:
    """The channels the server advertises to a client offering ``subprotocols``, by topic."""
    with connect(url, subprotocols=subprotocols, open_timeout=5) as ws:
        assert ws.subprotocol == expected
        return _greeting(ws)[1]


def _relay_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == SubprotocolRelay.thread_name]


def _session(view: LiveView, subprotocols: list[str]) -> tuple[str, dict, dict, dict]:
    """One client's session: the subprotocol, serverInfo, the estimate channel, the first estimate it receives."""
    with connect(view.url, subprotocols=subprotocols, open_timeout=5) as ws:
        info, channels = _greeting(ws)
        estimate = channels["/lidarodom/estimate"]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": estimate["id"]}]}))
        deadline = time.monotonic() + 5
        for k in range(1000):  # until the subscription has reached the server
            assert time.monotonic() < deadline, "no estimate came"
            view.publish(_item(k))
            try:
                frame = ws.recv(timeout=0.05)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == 1:  # message data
                sid, log_ns = struct.unpack_from("<IQ", frame, 1)
                assert sid == 7
                record = json.loads(frame[13:])
                assert log_ns == round(record["sensor_time"] * 1e9)
                return ws.subprotocol, info, estimate, record
    raise AssertionError("unreachable")


def test_the_estimate_channel_has_a_named_json_schema():
    with LiveView("127.0.0.1", 0) as view:
        channels = _advertised(view.url, [SDK])
    estimate = channels["/lidarodom/estimate"]
    assert ESTIMATE_SCHEMA_NAME == "lidarodom.Estimate"
    assert estimate["schemaName"] == "lidarodom.Estimate"  # not an auto-generated "schema-XXXX"
    assert estimate["encoding"] == "json" and estimate["schemaEncoding"] == "jsonschema"
    assert json.loads(estimate["schema"]) == ESTIMATE_SCHEMA
    assert channels["/lidarodom/points"]["schemaName"] == "foxglove.PointCloud"


def test_a_client_offering_both_subprotocols_gets_the_sdk_one():
    with LiveView("127.0.0.1", 0) as view:
        channels = _advertised(view.url, [OLD, SDK])
    assert channels["/lidarodom/estimate"]["schemaName"] == ESTIMATE_SCHEMA_NAME


def test_a_client_offering_only_the_older_subprotocol_connects():
    """Old-only and SDK clients get the same ws-protocol v1 messages; close() leaves no relay and frees the port."""
    with LiveView("127.0.0.1", 0) as view:
        port = view.port
        sessions = {offer: _session(view, [offer]) for offer in (OLD, SDK)}
        assert len(_relay_threads()) == 1
    for offer, (subprotocol, info, estimate, record) in sessions.items():
        assert subprotocol == offer
        assert info["name"] == "lidarodom live" and isinstance(info["capabilities"], list)  # the spec's fields
        assert estimate["topic"] == "/lidarodom/estimate" and isinstance(estimate["id"], int)
        assert estimate["schemaName"] == ESTIMATE_SCHEMA_NAME and estimate["encoding"] == "json"
        assert json.loads(estimate["schema"]) == ESTIMATE_SCHEMA  # inline, as v1 has it (no v1.1 schema table)
        k = round((record["sensor_time"] - 3_600_000.0) / 0.1)
        assert record["speed_kmh"] == pytest.approx((10.0 + k) * 3.6)  # the estimate published as k
        assert set(ESTIMATE_SCHEMA["properties"]) <= set(record)
    assert sessions[OLD][2] == sessions[SDK][2]  # the same advertisement under either name
    assert not _relay_threads()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers bind (TIME_WAIT of closed clients)
        s.bind(("127.0.0.1", port))  # free again


def _handshake(key: str, protocols: str) -> bytes:
    return (
        "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {protocols}\r\n\r\n"
    ).encode()


def _response_head(sock: socket.socket) -> bytes:
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = sock.recv(4096)
        assert chunk, head
        head += chunk
    return head.split(b"\r\n\r\n")[0]


def test_the_relay_reads_a_head_in_pieces_and_one_bad_connection_stops_no_other():
    with LiveView("127.0.0.1", 0) as view:
        address = ("127.0.0.1", view.port)
        with (
            socket.create_connection(address, timeout=5) as idle,  # connected, never sends a head
            socket.create_connection(address, timeout=5) as huge,  # a head past the cap
            socket.create_connection(address, timeout=5) as early,  # closes in the middle of its head
            socket.create_connection(address, timeout=5) as slow,  # its head in pieces
        ):
            huge.sendall(b"GET / HTTP/1.1\r\nX: " + b"a" * (HEAD_LIMIT + 10))
            early.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")
            early.shutdown(socket.SHUT_WR)
            request = _handshake("dGhlIHNhbXBsZSBub25jZQ==", OLD)
            for k in range(0, len(request), 17):
                slow.sendall(request[k : k + 17])
                time.sleep(0.002)
            head = _response_head(slow)
            assert head.startswith(b"HTTP/1.1 101")
            assert b"sec-websocket-protocol: foxglove.websocket.v1" in head.lower()
            assert b"s3pplmbitxaq9kygzzhzrbk+xoo=" in head.lower()  # RFC 6455's accept for that key
            assert huge.recv(4096) == b""  # closed by the relay
            assert early.recv(4096) == b""
            _advertised(view.url, [OLD], OLD)  # the others are served meanwhile
            _advertised(view.url, [SDK])
            assert idle.fileno() >= 0  # still open: it held up no one
    assert not _relay_threads()


def test_close_ends_the_connections_of_clients_still_attached():
    view = LiveView("127.0.0.1", 0)
    try:
        with connect(view.url, subprotocols=[OLD], open_timeout=5) as ws:
            _greeting(ws)
            view.close()
            assert not _relay_threads()
            with pytest.raises(ConnectionClosed):  # ended by the server, through the relay
                for _ in range(100):
                    ws.recv(timeout=5)
    finally:
        view.close()
    view.close()  # twice: nothing


def test_without_the_relay_the_sdk_still_refuses_an_old_only_client():
    """``legacy_subprotocol=False``: the SDK on the port itself; if it ever serves the old name, the relay can go."""
    with LiveView("127.0.0.1", 0, legacy_subprotocol=False) as view:
        assert not _relay_threads()
        assert _advertised(view.url, [SDK])["/lidarodom/estimate"]["schemaName"] == ESTIMATE_SCHEMA_NAME
        with pytest.raises(InvalidStatus) as refused:
            connect(view.url, subprotocols=[OLD], open_timeout=5)
    assert refused.value.response.status_code == 400


def test_a_port_in_use_is_an_oserror():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(OSError, match="pick another --view-port"):
            LiveView("127.0.0.1", s.getsockname()[1])
    assert not _relay_threads()


@pytest.mark.parametrize(
    "offer, upstream, rewritten",
    [
        (OLD, SDK, True),
        (f"x.other, {OLD}", f"x.other, {SDK}", True),
        (f"{OLD}, {SDK}", f"{OLD}, {SDK}", False),
        (f"{OLD}, foxglove.sdk.v1.1", f"{OLD}, foxglove.sdk.v1.1", False),
        (SDK, SDK, False),
        ("x.other", "x.other", False),
    ],
)
def test_only_an_old_only_offer_is_rewritten(offer, upstream, rewritten):
    head, legacy = rewrite_request_head(_handshake("a2V5", offer))
    assert legacy is rewritten
    assert (head == _handshake("a2V5", offer)) is not rewritten  # passed through byte for byte
    assert f"Sec-WebSocket-Protocol: {upstream}\r\n".encode() in head
    lower = b"GET / HTTP/1.1\r\nsec-websocket-protocol: " + OLD.encode() + b"\r\n\r\n"
    assert rewrite_request_head(lower) == (
        b"GET / HTTP/1.1\r\nsec-websocket-protocol: " + SDK.encode() + b"\r\n\r\n",
        True,
    )
