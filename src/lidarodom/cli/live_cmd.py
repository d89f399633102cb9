"""``lidarodom live``: speed and yaw rate from a Velodyne's UDP stream, one JSON line per scan."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import typer
from rich.markup import escape

from lidarodom.cli.app import (
    FORCE_HELP,
    JSON_LINES_SUFFIXES,
    JSON_SUFFIXES,
    MCAP_SUFFIXES,
    OutputFile,
    app,
    check_outputs,
    err_console,
    fail,
)
from lidarodom.cli.ros_options import (
    FRAME_ID_OPTION,
    ODOM_FRAME_OPTION,
    ODOM_TOPIC_OPTION,
    SIGMA_SPEED_OPTION,
    SIGMA_YAW_OPTION,
    TWIST_TOPIC_OPTION,
    mcap_options,
    model_sigma,
)
from lidarodom.sensors import sensor_rule


class _StatusLine:
    """Scans/s, estimates and dropped packets since the last line (stderr)."""

    def __init__(self, pipeline, receiver) -> None:
        self.pipeline, self.receiver = pipeline, receiver
        self._last_time, self._last_scans = time.monotonic(), 0

    def __call__(self) -> None:
        now, status = time.monotonic(), self.pipeline.status()
        scans = status["scans"]["scans"]
        rate = (scans - self._last_scans) / max(now - self._last_time, 1e-9)
        self._last_time, self._last_scans = now, scans
        p = status["packets"]
        err_console.print(
            f"{rate:5.1f} scans/s · {status['scans']['estimates']} estimates · packets "
            f"{p['received']:,} received, {p['dropped'] + self.receiver.overflow} dropped "
            f"(garbage {p['garbage']}, duplicate {p['duplicate']}, reordered {p['reordered']}, "
            f"overflow {self.receiver.overflow}), {p['lost']} lost, {p['restarts']} restarts",
            highlight=False,
        )


class _Outputs:
    """The optional outputs of a live run: the MCAP recording and the Foxglove view.

    A failed MCAP write stops the recording (its temporary file is removed: no complete-looking
    file) but not the run; the error is reported at the end with a non-zero exit.  A view that
    cannot publish a scan logs it and goes on.
    """

    def __init__(self, mcap, mcap_opts, sigma, view, view_host, view_port, predictor, pipeline, force) -> None:
        self.mcap, self.predictor, self.pipeline = mcap, predictor, pipeline
        self.writer = self.view = None
        self.error: str | None = None
        self.view_errors = 0
        if mcap is not None:
            from lidarodom.inference.ros_output import McapEstimateWriter

            self.writer = McapEstimateWriter(
                mcap, sigma=sigma, metadata={"source": "lidarodom live"}, force=force, **mcap_opts
            )
        if view:
            from lidarodom.live.view import LiveView

            try:
                self.view = LiveView(view_host, view_port, sigma=sigma)
            except BaseException:
                self.close(failed=True)
                raise

    def emit(self, item) -> None:
        if self.writer is not None:
            try:
                self.writer.add(item.estimate)
            except (OSError, ValueError) as exc:  # the writer kept what it had recorded, or nothing
                self.error = _recording_failed(self.mcap, self.writer, exc)
                err_console.print(f"[red]{escape(self.error)}[/]; the run goes on", highlight=False)
                self.writer = None
        if self.view is not None:
            try:
                self.view.publish(item, self.pipeline.last_points, self.predictor.last_image)
            except Exception as exc:
                self.view_errors += 1
                if self.view_errors == 1:
                    err_console.print(f"[yellow]live view: {escape(str(exc))}[/]", highlight=False)

    def close(self, *, failed: bool = False) -> dict:
        """Finish the recording (or drop it) and stop the view; what goes into the summary."""
        out: dict = {}
        if self.writer is not None:
            writer, self.writer = self.writer, None
            if failed:
                writer.discard()
            else:
                try:
                    writer.close()
                    out["mcap"] = {"path": str(self.mcap), "written": writer.written, "flagged": len(writer.flagged)}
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
        return f"--mcap {mcap}: recording failed ({exc}); no file written"
    return (
        f"--mcap {mcap}: recording failed ({exc}); the {writer.written} estimates recorded before are kept in "
        f"{kept}: recover it as docs/realtime.md says (`mcap recover`)"
    )


def _summary(pipeline, receiver) -> dict:
    status = pipeline.status()
    status["packets"]["overflow"] = receiver.overflow
    status["packets"]["dropped"] += receiver.overflow
    return status


@app.command("live")
def live_command(
    model: Path = typer.Argument(..., help="A checkpoint (.pt) or a graph from `lidarodom export` (.onnx)."),
    port: int = typer.Option(2368, min=0, max=65535, help="UDP port of the Velodyne data packets (0: any free)."),
    host: str = typer.Option("0.0.0.0", help="Address to listen on (the sensor's network interface)."),
    sensor: str = typer.Option("vlp16", help="Sensor: vlp16, puck-hires, hdl32e, vlp32c (the Velodynes live decodes)."),
    out: Path = typer.Option(None, "--out", "-o", help="Write the JSON lines here (.jsonl; default: stdout)."),
    backend: str = typer.Option("onnx-int8", help="For a .pt checkpoint: torch, onnx or onnx-int8."),
    cut_angle: float = typer.Option(
        None,
        help="Velodyne azimuth \\[deg] where revolutions are cut (default: where "
        "the stream starts); 178 for the simulator's pcaps.",
    ),
    duration: float = typer.Option(
        None, help="Stop after this many seconds (more than 0; default: run until Ctrl-C/SIGTERM)."
    ),
    status_every: float = typer.Option(1.0, min=0.0, help="Seconds between status lines on stderr (0 = none)."),
    summary: Path = typer.Option(None, help="Write the final counters (what was dropped and why) as JSON (.json)."),
    cache: bool = typer.Option(
        True,
        help="For a .pt checkpoint and an ONNX backend: keep the exported graph beside the checkpoint "
        "(best.pt.onnx-int8-<hash>.onnx) and reuse it while the checkpoint is unchanged; --no-cache "
        "exports in memory on every start.",
    ),
    realtime_priority: int = typer.Option(
        0,
        min=0,
        max=99,
        help="Run under SCHED_FIFO at this priority (1-99; 0 = normal): "
        "the latency tail on a busy machine is other processes taking the core.",
    ),
    mcap: Path = typer.Option(
        None, "--mcap", help="Record ROS 2 TwistWithCovarianceStamped + Odometry to this MCAP as it runs."
    ),
    frame_id: str = FRAME_ID_OPTION,
    odom_frame: str = ODOM_FRAME_OPTION,
    twist_topic: str = TWIST_TOPIC_OPTION,
    odom_topic: str = ODOM_TOPIC_OPTION,
    sigma_speed_kmh: float = SIGMA_SPEED_OPTION,
    sigma_yaw_degs: float = SIGMA_YAW_OPTION,
    filtered: bool = typer.Option(
        False, "--filter", help="Add speed_kmh_filtered, yaw_rate_dps_filtered: through the causal filter."
    ),
    smooth_lag: int = typer.Option(
        0,
        "--smooth-lag",
        min=0,
        max=20,
        help="Add smoothed_sensor_time, speed_kmh_smoothed, yaw_rate_dps_smoothed: the scan this many back, "
        "smoothed with the ones after it (0: off).",
    ),
    view: bool = typer.Option(False, "--view", help="Serve a Foxglove WebSocket: points, data image, estimates."),
    view_host: str = typer.Option("127.0.0.1", help="--view: address to serve on (0.0.0.0: every interface)."),
    view_port: int = typer.Option(8765, min=0, max=65535, help="--view: WebSocket port (Foxglove's default 8765)."),
    any_sensor: bool = typer.Option(
        False, "--any-sensor", help="Run anyway when a single-sensor model meets another --sensor."
    ),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
) -> None:
    """Receive Velodyne packets, assemble revolutions, and print one estimate per scan as a JSON line.

    Each line: sensor_time \\[s], speed_kmh, yaw_rate_dps (positive = left turn), speed_sigma_kmh, yaw_rate_sigma_degs
    (the model's own with a sigma head, else its validation RMS; sigma_source says which), quality and valid (drop
    lines with valid false), latency_ms (from the packet that completed the scan to the estimate), dt \\[s], points;
    with --filter also speed_kmh_filtered and yaw_rate_dps_filtered (the causal Kalman filter); with
    --smooth-lag K also smoothed_sensor_time, speed_kmh_smoothed and yaw_rate_dps_smoothed (the scan K
    lines back, smoothed with the K after it: later, and more accurate).
    Ctrl-C or SIGTERM stops it within 0.2 s and prints the counters of dropped, duplicate, reordered and lost packets.

    Example:

        lidarodom live paper.int8.onnx --port 2368 --out estimates.jsonl

        lidarodom live default --filter --smooth-lag 1 --out estimates.jsonl   # + causal and one-scan-late values

        lidarodom live run/best.pt --mcap drive.mcap --view   # then Foxglove: ws://127.0.0.1:8765
    """
    from lidarodom.inference.motion_filter import MotionFilter
    from lidarodom.inference.motion_smoother import FixedLagSmoother
    from lidarodom.live import LivePipeline, UdpReceiver, estimate_record, run_live
    from lidarodom.live.realtime import freeze_gc, set_realtime_priority

    sensor = _check_options(sensor, backend, duration, cut_angle)
    check_outputs(
        OutputFile("--out", out, JSON_LINES_SUFFIXES, "estimates.jsonl"),
        OutputFile("--summary", summary, JSON_SUFFIXES, "summary.json"),
        OutputFile("--mcap", mcap, MCAP_SUFFIXES, "drive.mcap"),
        force=force,
    )
    mcap_opts = mcap_options(mcap, frame_id, odom_frame, twist_topic, odom_topic)
    try:
        if realtime_priority:  # before the receiver starts its thread: threads inherit the policy
            set_realtime_priority(realtime_priority)
        predictor = _load_predictor(model, backend, cache, sensor=sensor, any_sensor=any_sensor)
        pipeline = LivePipeline(predictor, sensor=sensor, cut_angle_deg=cut_angle)
        sigma = model_sigma(predictor, sigma_speed_kmh, sigma_yaw_degs, required=mcap is not None)
        outputs = _Outputs(mcap, mcap_opts, sigma, view, view_host, view_port, predictor, pipeline, force)
        receiver = UdpReceiver(host, port)
    except (ImportError, ValueError, FileNotFoundError, OSError) as exc:
        if "outputs" in locals():
            outputs.close(failed=True)
        raise fail(str(exc)) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    deadline = time.monotonic() + duration if duration is not None else float("inf")
    sink = open(out, "w", encoding="utf-8") if out else sys.stdout  # noqa: SIM115 - closed in the finally below

    motion_filter = MotionFilter() if filtered else None
    smoother = FixedLagSmoother(smooth_lag) if smooth_lag else None

    def emit(item) -> None:
        outputs.emit(item)  # first: every line a consumer has seen is in the recording too, should it crash
        sink.write(json.dumps(estimate_record(item, sigma, motion_filter, smoother)) + "\n")
        sink.flush()  # one line per scan, visible to a consumer at once

    if outputs.view is not None:
        err_console.print(f"live view: Foxglove -> Open connection -> {outputs.view.url}", highlight=False)
    err_console.print(_ready_line(receiver, sensor, predictor), highlight=False)
    freeze_gc()  # everything loaded now lives for the whole run: a full collection here took 284 ms
    try:
        run_live(
            pipeline,
            receiver,
            emit=emit,
            should_stop=lambda: stop.is_set() or time.monotonic() > deadline,
            on_tick=_StatusLine(pipeline, receiver) if status_every > 0 else None,
            tick_s=status_every or 1.0,
        )
    finally:
        receiver.close()
        if out:
            sink.close()
        recorded = outputs.close()
    final = _summary(pipeline, receiver)
    final.update(recorded)
    if summary:
        from lidarodom.io_utils import atomic_write_text

        atomic_write_text(summary, json.dumps(final, indent=2))
    err_console.print(f"stopped: {json.dumps(final)}", highlight=False)
    if outputs.error:
        raise fail(outputs.error)
    _exit_now_if_standalone()


# why a sensor lidarodom knows for recordings and simulation is not one live decodes
_NOT_LIVE = {
    "hdl64e": "its packets need the per-laser calibration that velodyne-decoder gathers from a whole "
    "recorded capture, so live has no decoder for them; record a pcap and run `lidarodom predict` on it",
    "os1-64": "it is an Ouster, whose packets are not Velodyne packets",
    "os1-128": "it is an Ouster, whose packets are not Velodyne packets",
}


def _check_options(sensor: str, backend: str, duration: float | None, cut_angle: float | None) -> str:
    """Refuse (exit 2) the values typer's ranges cannot express; the sensor's table name."""
    import math

    from lidarodom.inference.backends import BACKENDS

    if duration is not None and not duration > 0:  # also NaN; a negative one would never stop
        raise fail(
            f"--duration {duration:g}: give a positive number of seconds, or leave it out to run until stopped", 2
        )
    if cut_angle is not None and not math.isfinite(cut_angle):
        raise fail(f"--cut-angle {cut_angle}: give an azimuth in degrees (0-360), or leave it out", 2)
    if backend not in BACKENDS:
        raise fail(f"--backend {backend}: unknown; give one of {', '.join(BACKENDS)}", 2)
    return _live_sensor(sensor)


def _live_sensor(name: str) -> str:
    """The table name of ``--sensor`` (aliases and case as :func:`lidarodom.sensors.get_sensor` takes them),
    refused (exit 2) unless live decodes its packets."""
    from lidarodom.sensors import get_sensor, packet_sensors

    live = ", ".join(packet_sensors())
    try:
        sensor = get_sensor(name).name
    except ValueError:
        raise fail(f"--sensor {name}: not a sensor lidarodom knows; live decodes {live}", 2) from None
    if sensor not in packet_sensors():
        why = _NOT_LIVE.get(sensor, "live has no decoder for its packets")
        raise fail(f"--sensor {name}: live decodes only {live}; not {sensor}: {why}", 2)
    return sensor


def _ready_line(receiver, sensor: str, predictor) -> str:
    graph = ""
    if predictor.cached_graph is not None:
        graph = f", {'cached' if predictor.cache_hit else 'exported to'} {predictor.cached_graph.name}"
    return f"listening on {receiver.address[0]}:{receiver.port} ({sensor}, {predictor.backend}{graph})"


def _load_predictor(model: Path, backend: str, cache: bool, *, sensor: str, any_sensor: bool):
    """:meth:`Predictor.load`, held to the sensor rule for ``--sensor`` (its warnings printed); a cached graph
    of live's own that no longer loads is named as such."""
    predictor = _load_cached(model, backend, cache)
    for warning in sensor_rule(predictor.sensors, [sensor], where=f"--sensor {sensor}", any_sensor=any_sensor):
        err_console.print(f"[yellow]warning:[/] {escape(warning)}")
    return predictor


def _load_cached(model: Path, backend: str, cache: bool):
    from lidarodom.inference.graph_cache import unreadable_cached_graph
    from lidarodom.inference.predictor import Predictor

    try:
        return Predictor.load(model, backend=backend, cache=cache)
    except ValueError as exc:
        broken = unreadable_cached_graph(model, backend) if cache else None
        if broken is None:
            raise
        raise ValueError(
            f"{broken}: the graph live exported from {model.name} and cached beside it does not load (cut off "
            "or corrupt); it is live's own cache, not your file: delete it to export afresh, or pass --no-cache"
        ) from exc


def _exit_now_if_standalone() -> None:
    """Skip the interpreter's teardown when this process is ``lidarodom live`` itself.

    Everything is closed and flushed by now; unloading torch alone takes 0.3-1.2 s
    here, which would break the promise to stop within a second of Ctrl-C/SIGTERM.
    Inside another program (tests calling the app in-process) it returns normally.
    """
    if os.path.basename(sys.argv[0]) in ("lidarodom", "__main__.py") and "live" in sys.argv[1:]:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
