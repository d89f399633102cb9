"""A whole live run: model, receiver, outputs, status, stop on a signal or a deadline, the final counters.

:class:`LiveSession` is ``lidarodom live`` without its command line: it loads the predictor (held
to the sensor rule), opens the optional recording (a rosbag2 folder) and Foxglove view, receives
until SIGINT, SIGTERM or the deadline, and returns the counters of what was received, dropped and
why.  It never prints: every line for a person (ready, status, warnings) goes to the ``report``
callback.

    summary = LiveSession(LiveConfig(model=Path("m.int8.onnx"), duration_s=10)).run(report=print_line)
"""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from pydantic import BaseModel, ConfigDict, Field

from lidarodom.errors import LidarodomError
from lidarodom.inference.refine import REFINE_HELP
from lidarodom.sensors import sensor_rule

__all__ = [
    "LIVE_OPTIONS",
    "LiveConfig",
    "LiveError",
    "LiveOutputs",
    "LiveSession",
    "LiveSummary",
    "Report",
    "check_live_options",
]

log = logging.getLogger(__name__)

#: ``report(level, line)``: level "info" (ready, the view's address), "status" (the periodic line),
#: "warning" or "error" (the run goes on); the line is plain text.
Report = Callable[[str, str], None]

# why a sensor lidarodom knows for recordings and simulation is not one live decodes
_NOT_LIVE = {
    "hdl64e": "its packets need the per-laser calibration that velodyne-decoder gathers from a whole "
    "recorded capture, so live has no decoder for them; record a pcap and run `lidarodom predict` on it",
    "os1-64": "it is an Ouster, whose packets are not Velodyne packets",
    "os1-128": "it is an Ouster, whose packets are not Velodyne packets",
}


class LiveError(LidarodomError, ValueError):
    """A live run cannot start as asked; the message names the option or file."""


class LiveConfig(BaseModel):
    """What a live run needs; the defaults are ``lidarodom live``'s, the descriptions its options' help."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    model: Path
    port: int = Field(2368, ge=0, le=65535, description="UDP port of the Velodyne data packets (0: any free).")
    host: str = Field("0.0.0.0", description="Address to listen on (the sensor's network interface).")
    sensor: str = Field(
        "vlp16", description="Sensor: vlp16, puck-hires, hdl32e, vlp32c (the Velodynes live decodes)."
    )  # a table name (check_live_options)
    out: Path | None = Field(None, description="Write the JSON lines here (.jsonl; - or default: stdout).")
    backend: str = Field("onnx-int8", description="For a .pt checkpoint: torch, onnx or onnx-int8.")
    refine: bool = Field(True, description=REFINE_HELP)
    cut_angle_deg: float | None = Field(
        None,
        description="Velodyne azimuth [deg] where revolutions are cut (default: where the stream starts); "
        "178 for the simulator's pcaps.",
    )
    duration_s: float | None = Field(
        None, description="Stop after this many seconds (more than 0; default: run until Ctrl-C/SIGTERM)."
    )
    status_every_s: float = Field(1.0, ge=0.0, description="Seconds between status lines on stderr (0 = none).")
    summary: Path | None = Field(
        None, description="Write the final counters (what was dropped and why) as JSON (.json)."
    )
    cache: bool = Field(
        True,
        description="For a .pt checkpoint and an ONNX backend: keep the exported graph beside the checkpoint "
        "(best.pt.onnx-int8-<hash>.onnx) and reuse it while the checkpoint is unchanged; --no-cache "
        "exports in memory on every start.",
    )
    realtime_priority: int = Field(
        0,
        ge=0,
        le=99,
        description="Run under SCHED_FIFO at this priority (1-99; 0 = normal): "
        "the latency tail on a busy machine is other processes taking the core.",
    )
    mcap: Path | None = Field(
        None,
        description="Record ROS 2 TwistWithCovarianceStamped + Odometry as it runs, as a rosbag2 folder: drive.mcap "
        "writes drive/ (drive.mcap, metadata.yaml), built in drive.partial/ until it stops.",
    )  # the rosbag2 folder: lidarodom.inference.ros_bag.bag_layout
    mcap_options: dict = Field(default_factory=dict)
    sigma: Any = None  # a ModelSigma for estimates without their own; None: the model's
    filtered: bool = Field(
        False, description="Add speed_kmh_filtered, yaw_rate_degs_filtered: through the causal filter."
    )
    smooth_lag: int = Field(
        0,
        ge=0,
        le=20,
        description="Add smoothed_sensor_time, speed_kmh_smoothed, yaw_rate_degs_smoothed: the scan this many back, "
        "smoothed with the ones after it (0: off).",
    )
    view: bool = Field(False, description="Serve a Foxglove WebSocket: points, data image, estimates.")
    view_host: str = Field("127.0.0.1", description="--view: address to serve on (0.0.0.0: every interface).")
    view_port: int = Field(8765, ge=0, le=65535, description="--view: WebSocket port (Foxglove's default 8765).")
    any_sensor: bool = Field(False, description="Run anyway when a single-sensor model meets another --sensor.")
    force: bool = Field(False, description="Overwrite output files that exist.")


#: The fields of :class:`LiveConfig` that ``lidarodom live`` takes as they are (one option each, same name).
LIVE_OPTIONS = (
    "model",
    "backend",
    "cache",
    "any_sensor",
    "host",
    "port",
    "cut_angle_deg",
    "duration_s",
    "status_every_s",
    "realtime_priority",
    "summary",
    "mcap",
    "filtered",
    "smooth_lag",
    "view",
    "view_host",
    "view_port",
    "force",
)


@dataclass
class LiveSummary:
    """The final counters (as written to ``summary``) and the recording's failure, if any."""

    counters: dict
    error: str | None = None


def check_live_options(*, sensor: str, backend: str, duration_s: float | None, cut_angle_deg: float | None) -> str:
    """The values typer's ranges cannot express, refused with :class:`LiveError`; the sensor's table name."""
    from lidarodom.inference.backends import BACKENDS
    from lidarodom.sensors import get_sensor, packet_sensors

    if duration_s is not None and not duration_s > 0:  # also NaN; a negative one would never stop
        raise LiveError(
            f"--duration {duration_s:g}: give a positive number of seconds, or leave it out to run until stopped"
        )
    if cut_angle_deg is not None and not math.isfinite(cut_angle_deg):
        raise LiveError(f"--cut-angle {cut_angle_deg}: give an azimuth in degrees (0-360), or leave it out")
    if backend not in BACKENDS:
        raise LiveError(f"--backend {backend}: unknown; give one of {', '.join(BACKENDS)}")
    live = ", ".join(packet_sensors())
    try:
        name = get_sensor(sensor).name
    except ValueError:
        raise LiveError(f"--sensor {sensor}: not a sensor lidarodom knows; live decodes {live}") from None
    if name not in packet_sensors():
        why = _NOT_LIVE.get(name, "live has no decoder for its packets")
        raise LiveError(f"--sensor {sensor}: live decodes only {live}; not {name}: {why}")
    return name


class LiveSession:
    """One live run of ``config`` (see the module docstring)."""

    def __init__(self, config: LiveConfig) -> None:
        self.config = config
        self.predictor = self.pipeline = self.receiver = self.outputs = None
        self.sigma = None
        self._recorded: dict = {}
        self._stop = threading.Event()

    def stop(self) -> None:
        """Ask :meth:`run` to return (thread-safe; what SIGINT and SIGTERM do)."""
        self._stop.set()

    def run(self, *, report: Report | None = None) -> LiveSummary:
        """Start, receive until a signal, :meth:`stop` or the deadline, close everything; the final counters.

        Raises (nothing started, nothing left open) when the model, an output or the address is unusable.
        """
        report = report or _log_report
        previous = _catch_signals(self.stop)  # before the ready line: a signal right after it must stop the run
        try:
            self._start(report)
            deadline = time.monotonic() + self.config.duration_s if self.config.duration_s else math.inf
            self._receive(report, deadline)
        finally:
            _restore_signals(previous)
        return self._summary()

    def _start(self, report: Report) -> None:
        from lidarodom.live.pipeline import LivePipeline
        from lidarodom.live.realtime import set_realtime_priority
        from lidarodom.live.receiver import UdpReceiver

        c = self.config
        try:
            _check_recording(c)  # before the model loads (seconds): a bag in the way is refused at once
            if c.realtime_priority:  # before the receiver starts its thread: threads inherit the policy
                set_realtime_priority(c.realtime_priority)
            self.predictor = _load_predictor(c, report)
            self.pipeline = LivePipeline(self.predictor, sensor=c.sensor, cut_angle_deg=c.cut_angle_deg)
            self.sigma = _sigma(c, self.predictor)
            self.outputs = LiveOutputs(c, self.sigma, self.predictor, self.pipeline, report)
            self.receiver = UdpReceiver(c.host, c.port)
        except BaseException:
            if self.outputs is not None:
                self.outputs.close(failed=True)
            raise
        if self.outputs.view is not None:
            report("info", f"live view: Foxglove -> Open connection -> {self.outputs.view.url}")
        report("info", _ready_line(self.receiver, c.sensor, self.predictor))

    def _receive(self, report: Report, deadline: float) -> None:
        from lidarodom.live.pipeline import run_live
        from lidarodom.live.realtime import freeze_gc

        c = self.config
        sink: TextIO = open(c.out, "w", encoding="utf-8") if c.out else sys.stdout  # noqa: SIM115 - closed below
        emit = self._emitter(sink)
        status = _StatusLine(self.pipeline, self.receiver, report) if c.status_every_s > 0 else None
        freeze_gc()  # everything loaded now lives for the whole run: a full collection here took 284 ms
        try:
            run_live(
                self.pipeline,
                self.receiver,
                emit=emit,
                should_stop=lambda: self._stop.is_set() or time.monotonic() > deadline,
                on_tick=status,
                tick_s=c.status_every_s or 1.0,
            )
        finally:
            self.receiver.close()
            if c.out:
                sink.close()
            self._recorded = self.outputs.close()

    def _emitter(self, sink: TextIO) -> Callable:
        from lidarodom.inference.motion_filter import MotionFilter
        from lidarodom.inference.motion_smoother import FixedLagSmoother
        from lidarodom.live.pipeline import estimate_record

        c, outputs, sigma = self.config, self.outputs, self.sigma
        motion_filter = MotionFilter() if c.filtered else None
        smoother = FixedLagSmoother(c.smooth_lag) if c.smooth_lag else None

        def emit(item) -> None:
            outputs.emit(item)  # first: every line a consumer has seen is in the recording too, should it crash
            sink.write(json.dumps(estimate_record(item, sigma, motion_filter, smoother)) + "\n")
            sink.flush()  # one line per scan, visible to a consumer at once

        return emit

    def _summary(self) -> LiveSummary:
        counters = self.pipeline.status()
        counters["packets"]["overflow"] = self.receiver.overflow
        counters["packets"]["dropped"] += self.receiver.overflow
        counters.update(self._recorded)
        if self.config.summary:
            from lidarodom.io_utils import atomic_write_text

            atomic_write_text(self.config.summary, json.dumps(counters, indent=2))
        return LiveSummary(counters, self.outputs.error)


class _StatusLine:
    """Scans/s, estimates and dropped packets since the last line."""

    def __init__(self, pipeline, receiver, report: Report) -> None:
        self.pipeline, self.receiver, self.report = pipeline, receiver, report
        self._last_time, self._last_scans = time.monotonic(), 0

    def __call__(self) -> None:
        now, status = time.monotonic(), self.pipeline.status()
        scans = status["scans"]["scans"]
        rate = (scans - self._last_scans) / max(now - self._last_time, 1e-9)
        self._last_time, self._last_scans = now, scans
        p, overflow = status["packets"], self.receiver.overflow
        self.report(
            "status",
            f"{rate:5.1f} scans/s · {status['scans']['estimates']} estimates · packets "
            f"{p['received']:,} received, {p['dropped'] + overflow} dropped "
            f"(garbage {p['garbage']}, duplicate {p['duplicate']}, reordered {p['reordered']}, "
            f"overflow {overflow}), {p['lost']} lost, {p['restarts']} restarts",
        )


def _sigma(config: LiveConfig, predictor):
    """The sigma of estimates without their own: the given one, else the model's validation RMS."""
    sigma = config.sigma if config.sigma is not None else predictor.model_sigma
    if sigma is None and config.mcap is not None:
        raise LiveError(
            "--mcap: the model records no validation RMS to take sigma from (a checkpoint from "
            "`lidarodom train` or `lidarodom calibrate` does); give --sigma-speed-kmh and --sigma-yaw-degs"
        )
    return sigma


def _check_recording(config: LiveConfig) -> None:
    """Refuse an ``--mcap`` whose rosbag2 folder exists (unless ``force`` and it is lidarodom's), or whose
    ``BAG.partial`` a recording that did not finish left (unless ``force``): :class:`LiveError`."""
    if config.mcap is None:
        return
    from lidarodom.inference.mcap_recovery import partial_path
    from lidarodom.inference.ros_bag import bag_layout, is_lidarodom_bag

    try:
        bag, _ = bag_layout(config.mcap)
    except ValueError as exc:
        raise LiveError(f"--mcap {exc}") from None
    ours = bag.is_dir() and is_lidarodom_bag(bag)
    if bag.exists() and not (config.force and ours):
        hint = "pass --force to replace it, or" if ours else "not a bag lidarodom wrote, so never replaced:"
        raise LiveError(f"--mcap {config.mcap}: its rosbag2 folder {bag} exists; {hint} choose another name")
    partial = partial_path(bag)
    if partial.exists() and not config.force:
        raise LiveError(
            f"--mcap {config.mcap}: {partial} exists, left by a recording that did not finish (or not lidarodom's); "
            f"recover it first (lidarodom.inference.ros_bag.recover_bag({str(partial)!r}) writes {bag}; "
            'docs/realtime.md, "A crash of live --mcap"), move it away, or pass --force to record over it'
        )


def _load_predictor(config: LiveConfig, report: Report):
    """:meth:`Predictor.load`, held to the sensor rule (its warnings reported); a cached graph of live's
    own that no longer loads is named as such."""
    from lidarodom.inference.graph_cache import unreadable_cached_graph
    from lidarodom.inference.predictor import Predictor

    model = Path(config.model)
    try:
        predictor = Predictor.load(model, backend=config.backend, cache=config.cache)
    except ValueError as exc:
        broken = unreadable_cached_graph(model, config.backend) if config.cache else None
        if broken is None:
            raise
        raise LiveError(
            f"{broken}: the graph live exported from {model.name} and cached beside it does not load (cut off "
            "or corrupt); it is live's own cache, not your file: delete it to export afresh, or pass --no-cache"
        ) from exc
    predictor.use_refinement(config.refine)
    where = f"--sensor {config.sensor}"
    for warning in sensor_rule(predictor.sensors, [config.sensor], where=where, any_sensor=config.any_sensor):
        report("warning", warning)
    return predictor


def _ready_line(receiver, sensor: str, predictor) -> str:
    graph = ""
    if predictor.cached_graph is not None:
        graph = f", {'cached' if predictor.cache_hit else 'exported to'} {predictor.cached_graph.name}"
    return f"listening on {receiver.address[0]}:{receiver.port} ({sensor}, {predictor.backend}{graph})"


def _catch_signals(handler: Callable[[], None]) -> dict:
    """SIGINT and SIGTERM call ``handler`` (main thread only: elsewhere Python cannot set them); the old ones."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, lambda *_: handler()) for sig in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(previous: dict) -> None:
    for sig, old in previous.items():
        signal.signal(sig, old)


def _log_report(level: str, line: str) -> None:
    log.log(logging.WARNING if level in ("warning", "error") else logging.INFO, "%s", line)


class LiveOutputs:
    """The optional outputs of a live run: the MCAP recording (a rosbag2 folder) and the Foxglove view.

    The recording is built in ``BAG.partial`` and renamed onto the bag folder when it closes
    (:mod:`lidarodom.inference.ros_bag`).  A failed write stops the recording but not the run:
    a recording that holds estimates keeps its ``BAG.partial`` for
    :func:`~lidarodom.inference.ros_bag.recover_bag`, an empty one is removed, and never is a bag
    folder left that looks complete; :attr:`error` says so at the end.  A view that cannot
    publish a scan reports it once and goes on.
    """

    def __init__(self, config: LiveConfig, sigma, predictor, pipeline, report: Report) -> None:
        self.mcap, self.predictor, self.pipeline, self.report = config.mcap, predictor, pipeline, report
        self.writer = self.view = None
        self.error: str | None = None
        self.view_errors = 0
        if config.mcap is not None:
            from lidarodom.inference.ros_output import McapEstimateWriter

            self.writer = McapEstimateWriter(
                config.mcap,
                sigma=sigma,
                metadata={"source": "lidarodom live"},
                force=config.force,
                **config.mcap_options,
            )
        if config.view:
            from lidarodom.live.view import LiveView

            try:
                self.view = LiveView(config.view_host, config.view_port, sigma=sigma)
            except BaseException:
                self.close(failed=True)
                raise

    def emit(self, item) -> None:
        """Record and publish one estimate."""
        if self.writer is not None:
            try:
                self.writer.add(item.estimate)
            except (OSError, ValueError) as exc:  # the writer kept what it had recorded, or nothing
                self.error = _recording_failed(self.mcap, self.writer, exc)
                self.report("error", f"{self.error}; the run goes on")
                self.writer = None
        if self.view is not None:
            try:
                self.view.publish(item, self.pipeline.last_points, self.predictor.last_image)
            except Exception as exc:  # a viewer's trouble must never stop the estimates
                self.view_errors += 1
                if self.view_errors == 1:
                    self.report("warning", f"live view: {exc}")

    def close(self, *, failed: bool = False) -> dict:
        """Finish the recording (or drop it) and stop the view; what goes into the summary."""
        out: dict = {}
        if self.writer is not None:
            writer, self.writer = self.writer, None
            if failed:
                writer.discard()
            else:
                try:
                    writer.close()  # the rosbag2 folder renamed into place: the summary names the folder
                    out["mcap"] = {"path": str(writer.bag), "written": writer.written, "flagged": len(writer.flagged)}
                except (OSError, ValueError) as exc:
                    self.error = _recording_failed(self.mcap, writer, exc)
        if self.view is not None:
            view, self.view = self.view, None
            out["view"] = {"published": view.published, "errors": self.view_errors}
            view.close()
        return out


def _recording_failed(mcap: Path, writer, exc: Exception) -> str:
    kept = writer.kept_partial
    if kept is None:
        return f"--mcap {mcap}: recording failed ({exc}); no bag written"
    return (
        f"--mcap {mcap}: recording failed ({exc}); the {writer.written} estimates recorded before are kept in "
        f"{kept}: recover them with lidarodom.inference.ros_bag.recover_bag({str(kept)!r}), which writes "
        f'{writer.bag} (docs/realtime.md, "A crash of live --mcap")'
    )
