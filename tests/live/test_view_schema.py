"""The live view's estimate channel as a Foxglove client sees it: a named JSON schema; the subprotocols served."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("foxglove", reason="needs the 'view' extra (foxglove-sdk)")
pytest.importorskip("websockets", reason="the test client needs websockets")

from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from lidarodom.live.view import ESTIMATE_SCHEMA, ESTIMATE_SCHEMA_NAME, LiveView


def _advertised(url: str, subprotocols: list[str]) -> dict[str, dict]:
    """The channels the server advertises to a client offering ``subprotocols``, by topic."""
    with connect(url, subprotocols=subprotocols, open_timeout=10) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        for _ in range(10):  # serverInfo, then advertise
            message = json.loads(ws.recv(timeout=10))
            if message.get("op") == "advertise":
                return {c["topic"]: c for c in message["channels"]}
    raise AssertionError("the server advertised no channels")


def test_the_estimate_channel_has_a_named_json_schema():
    with LiveView("127.0.0.1", 0) as view:
        channels = _advertised(view.url, ["foxglove.sdk.v1"])
    estimate = channels["/lidarodom/estimate"]
    assert ESTIMATE_SCHEMA_NAME == "lidarodom.Estimate"
    assert estimate["schemaName"] == "lidarodom.Estimate"  # not an auto-generated "schema-XXXX"
    assert estimate["encoding"] == "json" and estimate["schemaEncoding"] == "jsonschema"
    assert json.loads(estimate["schema"]) == ESTIMATE_SCHEMA
    assert channels["/lidarodom/points"]["schemaName"] == "foxglove.PointCloud"


def test_a_client_offering_both_subprotocols_gets_the_sdk_one():
    with LiveView("127.0.0.1", 0) as view:
        channels = _advertised(view.url, ["foxglove.websocket.v1", "foxglove.sdk.v1"])
    assert channels["/lidarodom/estimate"]["schemaName"] == ESTIMATE_SCHEMA_NAME


@pytest.mark.xfail(
    strict=True,
    raises=InvalidStatus,
    reason="foxglove-sdk 0.30.3 accepts only the foxglove.sdk.v1 subprotocol and has no option for another: "
    "a client offering only foxglove.websocket.v1 gets HTTP 400 (lidarodom.live.view's docstring)",
)
def test_a_client_offering_only_the_older_subprotocol_connects():
    with (
        LiveView("127.0.0.1", 0) as view,
        connect(view.url, subprotocols=["foxglove.websocket.v1"], open_timeout=10) as ws,
    ):
        assert ws.subprotocol == "foxglove.websocket.v1"
