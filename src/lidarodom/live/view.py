"""A live view of ``lidarodom live`` in Foxglove: a Foxglove WebSocket server (foxglove-sdk, the ``view`` extra).

Channels, each message stamped with the scan's sensor time:

* ``/lidarodom/points`` (``foxglove.PointCloud``): the scan that completed the estimate, x y z
  float32 in the sensor frame (``frame_id``);
* ``/lidarodom/image`` (``foxglove.RawImage``, mono8): the scan's data image, each of its rows
  drawn ``image_row_scale`` pixels high (8 rows are too thin to see);
* ``/lidarodom/estimate`` (JSON, the schema ``lidarodom.Estimate``: :data:`ESTIMATE_SCHEMA`):
  ``speed_kmh`` and ``yaw_rate_degs`` with their sigma and the 1-sigma band (``*_lower``,
  ``*_upper``) for a Plot panel; ``sigma_source`` says where sigma came from
  (:mod:`lidarodom.inference.uncertainty`), null fields when there is none; ``quality`` (null
  when unknown) and ``valid`` (``Estimate.valid``).

Nothing is encoded while no client is subscribed to a channel, so the view costs the
pipeline nothing until someone looks.  Open it in Foxglove: *Open connection* ->
*Foxglove WebSocket* -> ``ws://HOST:PORT`` (docs/realtime.md).

The subprotocols: the SDK server speaks ``foxglove.sdk.v1`` (and ``foxglove.sdk.v1.1``) only,
and foxglove-sdk 0.30 has no option for another.  So by default it listens on a loopback port
of its own and a :class:`~lidarodom.live.view_relay.SubprotocolRelay` listens on ``host:port``:
a client that offers only the older ``foxglove.websocket.v1`` (clients written for
foxglove_bridge 0.x, e.g. Lichtblick releases before it added ``foxglove.sdk.v1``) is served
``foxglove.sdk.v1``, the same protocol under its new name, and told ``foxglove.websocket.v1``;
every other client's bytes pass through unchanged.  ``legacy_subprotocol=False`` puts the SDK
server on ``host:port`` itself, no relay, and old-only clients are refused with HTTP 400.
"""

from __future__ import annotations

import json
import logging

import numpy as np

from lidarodom.inference.estimate import reported_quality
from lidarodom.inference.uncertainty import ModelSigma, report_sigma
from lidarodom.live.view_relay import SubprotocolRelay
from lidarodom.optional import require
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["DEFAULT_VIEW_PORT", "ESTIMATE_SCHEMA", "ESTIMATE_SCHEMA_NAME", "LiveView"]

log = logging.getLogger(__name__)

DEFAULT_VIEW_PORT = 8765  # Foxglove's default
ESTIMATE_SCHEMA_NAME = "lidarodom.Estimate"  # what Foxglove's panels list (a bare dict gets "schema-<hash>")
_NUMBER = {"type": ["number", "null"]}
ESTIMATE_SCHEMA = {
    "type": "object",
    "properties": {
        "sensor_time": {"type": "number"},
        **{
            f"{name}{suffix}": _NUMBER
            for name in ("speed_kmh", "yaw_rate_degs")
            for suffix in ("", "_sigma", "_lower", "_upper")
        },
        "sigma_source": {"type": ["string", "null"]},
        "quality": _NUMBER,
        "valid": {"type": "boolean"},
        "latency_ms": {"type": "number"},
        "points": {"type": "integer"},
    },
}


def _ns(stamp: float) -> int:
    return max(int(round(stamp * 1e9)), 0)


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port, see :attr:`port`) and its channels.

    ``legacy_subprotocol`` (default): clients offering only ``foxglove.websocket.v1`` are served
    too, through a relay in front of the SDK server (the module's docstring).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_VIEW_PORT,
        *,
        sigma: ModelSigma | None = None,
        frame_id: str = "velodyne",
        image_row_scale: int = 8,
        legacy_subprotocol: bool = True,
    ) -> None:
        fg = require("foxglove", extra="view", purpose="live --view needs the 'view' extra (foxglove-sdk)")
        from foxglove.channels import PointCloudChannel, RawImageChannel

        self._fg = fg
        self.sigma, self.frame_id, self.row_scale = sigma, frame_id, max(int(image_row_scale), 1)
        self._context = fg.Context()  # our own: two views in one process never share channels
        self._relay: SubprotocolRelay | None = None
        self._server = None
        try:
            if legacy_subprotocol:  # bound first, so a port in use fails before the SDK starts
                self._relay = SubprotocolRelay(host, int(port))
            sdk_host, sdk_port = ("127.0.0.1", 0) if self._relay is not None else (host, int(port))
            self._server = fg.start_server(name="lidarodom live", host=sdk_host, port=sdk_port, context=self._context)
            self._port = int(self._server.port)
            if self._relay is not None:
                self._relay.start(self._port)
                self._port = self._relay.port
        except Exception as exc:  # the SDK raises its own error type for a port in use
            self.close()
            raise OSError(f"cannot serve the live view on {host}:{port} ({exc}); pick another --view-port") from None
        self.host = host
        self._points = PointCloudChannel("/lidarodom/points", context=self._context)
        self._image = RawImageChannel("/lidarodom/image", context=self._context)
        schema = fg.Schema(
            name=ESTIMATE_SCHEMA_NAME, encoding="jsonschema", data=json.dumps(ESTIMATE_SCHEMA).encode("utf-8")
        )
        self._estimate = fg.Channel(
            "/lidarodom/estimate", schema=schema, message_encoding="json", context=self._context
        )
        self.published = 0

    @property
    def port(self) -> int:
        """The port clients connect to (the relay's, or the SDK server's without one)."""
        return self._port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def publish(self, item, points: np.ndarray | None = None, image: np.ndarray | None = None) -> None:
        """One :class:`~lidarodom.live.LiveEstimate`, its scan's points (N, >=3) and data image (H, W) in [0, 1]."""
        stamp = float(item.sensor_time)
        t_ns = _ns(stamp)
        if self._estimate.has_sinks():
            self._estimate.log(self.estimate_record(item), log_time=t_ns)
        if points is not None and self._points.has_sinks():
            self._points.log(self._cloud(points, t_ns), log_time=t_ns)
        if image is not None and self._image.has_sinks():
            self._image.log(self._raw_image(image, t_ns), log_time=t_ns)
        self.published += 1

    def estimate_record(self, item) -> dict:
        """The JSON of ``/lidarodom/estimate`` for one live estimate (report units)."""
        est = item.estimate
        v, w = est.speed * MPS_TO_KMH, est.yaw_rate * RADS_TO_DEGS
        record = {"sensor_time": float(item.sensor_time), "speed_kmh": v, "yaw_rate_degs": w}
        sigma = report_sigma(est, self.sigma)
        if sigma is not None:
            s_v, s_w, source = sigma
            record |= {
                "speed_kmh_sigma": s_v,
                "speed_kmh_lower": v - s_v,
                "speed_kmh_upper": v + s_v,
                "yaw_rate_degs_sigma": s_w,
                "yaw_rate_degs_lower": w - s_w,
                "yaw_rate_degs_upper": w + s_w,
                "sigma_source": source,
            }
        else:  # no usable sigma: the band is left out, never drawn from a NaN
            record |= {f"{n}{s}": None for n in ("speed_kmh", "yaw_rate_degs") for s in ("_sigma", "_lower", "_upper")}
            record["sigma_source"] = None
        record |= {"quality": reported_quality(est), "valid": bool(est.valid)}
        record |= {"latency_ms": float(item.latency_s) * 1e3, "points": int(item.points)}
        return record

    def _timestamp(self, t_ns: int):
        return self._fg.messages.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)

    def _cloud(self, points: np.ndarray, t_ns: int):
        m = self._fg.messages
        xyz = np.ascontiguousarray(np.asarray(points)[:, :3], dtype="<f4")
        f32 = m.PackedElementFieldNumericType.Float32
        return m.PointCloud(
            timestamp=self._timestamp(t_ns),
            frame_id=self.frame_id,
            pose=m.Pose(position=m.Vector3(x=0.0, y=0.0, z=0.0), orientation=m.Quaternion(x=0, y=0, z=0, w=1)),
            point_stride=12,
            fields=[m.PackedElementField(name=n, offset=4 * k, type=f32) for k, n in enumerate("xyz")],
            data=xyz.tobytes(),
        )

    def _raw_image(self, image: np.ndarray, t_ns: int):
        pixels = np.repeat(np.clip(np.nan_to_num(np.asarray(image, np.float32)), 0, 1) * 255, self.row_scale, axis=0)
        pixels = np.ascontiguousarray(pixels.round().astype(np.uint8))
        height, width = pixels.shape
        return self._fg.messages.RawImage(
            timestamp=self._timestamp(t_ns),
            frame_id="data_image",
            width=width,
            height=height,
            encoding="mono8",
            step=width,
            data=pixels.tobytes(),
        )

    def close(self) -> None:
        """Stop the SDK server (it closes its clients' sessions), then the relay and its connections; idempotent."""
        relay, self._relay = self._relay, None
        server, self._server = self._server, None
        if server is not None:
            server.stop()
        if relay is not None:
            relay.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
