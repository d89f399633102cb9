"""``lidarodom live``: speed and yaw rate from a Velodyne's UDP stream, one JSON line per scan."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import typer
from rich.markup import escape

from lidarodom.cli.app import (
    FORCE_OPTION,
    JSON_LINES_SUFFIXES,
    JSON_SUFFIXES,
    MCAP_SUFFIXES,
    QUIET_OPTION,
    STDOUT,
    OutputFile,
    app,
    check_outputs,
    err_console,
    fail,
    handle_errors,
    is_quiet,
    set_output_mode,
    warn,
)
from lidarodom.cli.ros_options import (
    FRAME_ID_OPTION,
    ODOM_FRAME_OPTION,
    ODOM_TOPIC_OPTION,
    SIGMA_SPEED_OPTION,
    SIGMA_YAW_OPTION,
    TWIST_TOPIC_OPTION,
    mcap_options,
    user_sigma,
)


@app.command("live")
def live_command(
    model: Path = typer.Argument(..., help="A checkpoint (.pt) or a graph from `lidarodom export` (.onnx)."),
    port: int = typer.Option(2368, min=0, max=65535, help="UDP port of the Velodyne data packets (0: any free)."),
    host: str = typer.Option("0.0.0.0", help="Address to listen on (the sensor's network interface)."),
    sensor: str = typer.Option("vlp16", help="Sensor: vlp16, puck-hires, hdl32e, vlp32c (the Velodynes live decodes)."),
    out: Path = typer.Option(None, "--out", "-o", help="Write the JSON lines here (.jsonl; - or default: stdout)."),
    backend: str = typer.Option("onnx-int8", help="For a .pt checkpoint: torch, onnx or onnx-int8."),
    cut_angle_deg: float = typer.Option(
        None,
        "--cut-angle",
        help="Velodyne azimuth \\[deg] where revolutions are cut (default: where "
        "the stream starts); 178 for the simulator's pcaps.",
    ),
    duration_s: float = typer.Option(
        None, "--duration", help="Stop after this many seconds (more than 0; default: run until Ctrl-C/SIGTERM)."
    ),
    status_every_s: float = typer.Option(
        1.0, "--status-every", min=0.0, help="Seconds between status lines on stderr (0 = none)."
    ),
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
        None,
        "--mcap",
        help="Record ROS 2 TwistWithCovarianceStamped + Odometry as it runs, as a rosbag2 folder: drive.mcap "
        "writes drive/ (drive.mcap, metadata.yaml), built in drive.partial/ until it stops.",
    ),
    frame_id: str = FRAME_ID_OPTION,
    odom_frame: str = ODOM_FRAME_OPTION,
    twist_topic: str = TWIST_TOPIC_OPTION,
    odom_topic: str = ODOM_TOPIC_OPTION,
    sigma_speed_kmh: float = SIGMA_SPEED_OPTION,
    sigma_yaw_degs: float = SIGMA_YAW_OPTION,
    filtered: bool = typer.Option(
        False, "--filter", help="Add speed_kmh_filtered, yaw_rate_degs_filtered: through the causal filter."
    ),
    smooth_lag: int = typer.Option(
        0,
        "--smooth-lag",
        min=0,
        max=20,
        help="Add smoothed_sensor_time, speed_kmh_smoothed, yaw_rate_degs_smoothed: the scan this many back, "
        "smoothed with the ones after it (0: off).",
    ),
    view: bool = typer.Option(False, "--view", help="Serve a Foxglove WebSocket: points, data image, estimates."),
    view_host: str = typer.Option("127.0.0.1", help="--view: address to serve on (0.0.0.0: every interface)."),
    view_port: int = typer.Option(8765, min=0, max=65535, help="--view: WebSocket port (Foxglove's default 8765)."),
    any_sensor: bool = typer.Option(
        False, "--any-sensor", help="Run anyway when a single-sensor model meets another --sensor."
    ),
    force: bool = FORCE_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Receive Velodyne packets, assemble revolutions, and print one estimate per scan as a JSON line.

    Each line: sensor_time \\[s], speed_kmh \\[km/h], yaw_rate_degs \\[deg/s] (positive = left turn),
    speed_kmh_sigma, yaw_rate_degs_sigma (the model's own with a sigma head, else its validation RMS;
    sigma_source says which), quality and valid (drop lines with valid false), latency_ms (from the packet
    that completed the scan to the estimate), dt \\[s], points; with --filter also speed_kmh_filtered and
    yaw_rate_degs_filtered (the causal Kalman filter); with --smooth-lag K also smoothed_sensor_time,
    speed_kmh_smoothed and yaw_rate_degs_smoothed (the scan K lines back, smoothed with the K after it:
    later, and more accurate).
    Ctrl-C or SIGTERM stops it within 0.2 s and prints the counters of dropped, duplicate, reordered and lost packets.

    Example:

        lidarodom live paper.int8.onnx --port 2368 --out estimates.jsonl

        lidarodom live default --filter --smooth-lag 1 --out estimates.jsonl   # + causal and one-scan-late values

        lidarodom live run/best.pt --mcap drive.mcap --view   # then Foxglove: ws://127.0.0.1:8765
    """
    from lidarodom.live.session import LIVE_OPTIONS, LiveConfig, LiveSession, check_live_options

    options = dict(locals())  # the parameters, most named as LiveConfig's fields
    out = None if out is None or str(out) == STDOUT else out  # the JSON lines are the data: stdout by default
    set_output_mode(quiet=quiet, data_on_stdout=out is None)
    with handle_errors(code=2):  # a value typer's ranges cannot express: a usage error
        sensor = check_live_options(sensor=sensor, backend=backend, duration_s=duration_s, cut_angle_deg=cut_angle_deg)
    check_outputs(
        OutputFile("--out", out, JSON_LINES_SUFFIXES, "estimates.jsonl"),
        OutputFile("--summary", summary, JSON_SUFFIXES, "summary.json"),
        OutputFile("--mcap", mcap, MCAP_SUFFIXES, "drive.mcap"),
        force=force,
    )
    config = LiveConfig(
        **{name: options[name] for name in LIVE_OPTIONS},
        out=out,
        sensor=sensor,
        mcap_options=mcap_options(mcap, frame_id, odom_frame, twist_topic, odom_topic),
        sigma=user_sigma(sigma_speed_kmh, sigma_yaw_degs),
    )
    with handle_errors():
        result = LiveSession(config).run(report=_report)
    if not is_quiet():
        err_console.print(f"stopped: {json.dumps(result.counters)}", highlight=False, markup=False)
    if result.error:
        raise fail(result.error)
    _exit_now_if_standalone()


def _report(level: str, line: str) -> None:
    """A line of the live session, on stderr (stdout carries the estimates)."""
    if level == "warning":
        warn(line)
    elif level == "error":
        err_console.print(f"[red]{escape(line)}[/]", highlight=False, soft_wrap=True)
    elif not is_quiet():
        err_console.print(line, highlight=False, markup=False)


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
