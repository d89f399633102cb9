"""A simulation as its options ask for it: every check before the (slow) planning, then the run.

:func:`check_request` refuses what cannot go together and returns the configuration (and, to
stream into a store, the image spec the store takes); :func:`run_request` writes the KITTI
layout or streams into the store, reporting progress by callback; :func:`planning_line` and
:func:`summary_lines` (the drives' table, :func:`drive_table`) are what a command shows.  Nothing here prints:
notes go to the ``note`` callback.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["SimRequest", "check_request", "drive_table", "planning_line", "run_request", "summary_lines"]

# units without brackets: "yaw rate deg/s" wraps in an 80-column terminal where "[deg/s]" would be cut
DRIVE_HEADERS = ("seq", "role", "scene", "sensor", "frames", "areas", "km", "min", "speed km/h", "yaw rate deg/s")


class SimRequest(BaseModel):
    """What to simulate and where: ``out`` (KITTI layout) or ``store`` (streamed), never both."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    out: Path | None = Field(None, description="Output folder (KITTI Odometry layout inside).")
    store: Path | None = Field(
        None,
        description="Stream the frames straight into this dataset store instead (no scans on disk; "
        "created or appended to).",
    )
    preset: str = Field("demo", description="tiny | demo | paper | wide | scenes | envelope")
    seed: int = Field(0, description="Random seed: same seed, same files.")
    sensor: str | None = Field(
        None,
        description="Every drive's sensor: vlp16 (default) | puck-hires | vlp32c | hdl32e | hdl64e (as on the KITTI "
        "car) | os1-64 | os1-128.  Preset wide: default one per drive (test drives: os1-128).",
    )
    pcap: bool = Field(False, description="Also write velodyne.pcap per sequence (VLP-16 only).")
    no_distortion: bool = Field(False, description="Fire the whole sweep from one pose.")
    spec: str = Field("paper", description="--store: image spec name (see `lidarodom image --help`).")
    image_dtype: str = Field("float16", description="--store: float16 | float32 | uint8.")
    labels: str = Field("imu", description="--store: imu (measured, as `lidarodom build` takes imu.csv) | imu-true.")
    all_rays: bool = Field(
        False,
        description="--store: cast every ray, not only those the data image can use (same images, about 1.6x slower).",
    )
    force: bool = Field(
        False, description="--out only: write into a folder that is not a simulation (--store never overwrites)."
    )


def check_request(request: SimRequest):
    """(configuration, image spec or None): every refusal before the planning, nothing written (ValueError)."""
    _check_flags(request)
    config = _config(request)
    if request.out is not None:  # a real dataset is never overwritten
        from lidarodom.sim.writer import check_sim_folder

        check_sim_folder(request.out, force=request.force)
        return config, None
    return config, _store_spec(request)


def _check_flags(r: SimRequest) -> None:
    if (r.out is None) == (r.store is None):
        raise ValueError("give exactly one of --out (KITTI layout) or --store (stream into a dataset store)")
    if r.store is not None and r.pcap:
        raise ValueError("--pcap writes the scans as packets; it needs --out, not --store")
    if r.store is not None and r.force:
        raise ValueError("--force applies to --out only; --store appends to a store and never overwrites: leave it out")


def _config(r: SimRequest):
    """The preset's configuration with the flags applied; --pcap's drives checked before the planning."""
    from lidarodom.sensors import get_sensor
    from lidarodom.sim import make_preset
    from lidarodom.sim.lidar import sensor_at_rate
    from lidarodom.sim.pcap import check_pcap_rate

    config = make_preset(r.preset, seed=r.seed, sensor=r.sensor)
    if r.no_distortion:
        config.lidar.motion_distortion = False
    if r.pcap:  # VLP-16 drives whose revolutions fill whole packets (5 or 10 Hz)
        if config.sensor not in ("vlp16", "vlp-16"):
            raise ValueError("--pcap writes VLP-16 packets; use --sensor vlp16")
        for d in config.drives:
            check_pcap_rate(sensor_at_rate(get_sensor(config.sensor), d.rotation_hz), f"sequence {d.sequence}")
    return config


def _store_spec(r: SimRequest):
    """The image spec for the store, once the store is known to take its images."""
    from lidarodom.data.store import IMAGE_DTYPES
    from lidarodom.image import get_spec
    from lidarodom.sim.to_store import check_store

    if r.image_dtype not in IMAGE_DTYPES:
        raise ValueError(f"--image-dtype {r.image_dtype}: unknown; use one of {', '.join(IMAGE_DTYPES)}")
    try:
        image_spec = get_spec(r.spec)
    except ValueError as exc:
        raise ValueError(f"--spec: {exc}") from None
    check_store(r.store, spec=image_spec, image_dtype=r.image_dtype)
    return image_spec


def run_request(
    sim, request: SimRequest, image_spec=None, *, on_frames: Callable[[int], None], note: Callable[[str], None]
) -> Path:
    """Write or stream ``sim``; ``on_frames(done)`` counts the frames of all drives; the folder of the side files.

    The disk space is checked first (the paper preset's scans take ~17 GB): a run that cannot fit never starts.
    """
    if request.store is None:
        _write(sim, request, on_frames=on_frames, note=note)
        return request.out
    return _stream(sim, request, image_spec, on_frames=on_frames, note=note)


def _write(sim, r: SimRequest, *, on_frames, note) -> None:
    from lidarodom.sim import write_kitti_dataset
    from lidarodom.sim.disk import kitti_disk_need

    need = kitti_disk_need(sim, r.out, pcap=r.pcap)
    note(need.describe())
    need.check()
    done = [0]

    def on_frame(_frame) -> None:
        done[0] += 1
        on_frames(done[0])

    write_kitti_dataset(sim, r.out, pcap=r.pcap, on_frame=on_frame, force=r.force)


def _stream(sim, r: SimRequest, image_spec, *, on_frames, note) -> Path:
    from lidarodom.sim.disk import store_disk_need
    from lidarodom.sim.to_store import stream_to_store

    need = store_disk_need(sim, r.store, spec=image_spec, image_dtype=r.image_dtype)
    note(need.describe())
    need.check()
    offset = {d.config.sequence: sum(e.config.n_frames for e in sim.drives[:k]) for k, d in enumerate(sim.drives)}
    folder, reports = stream_to_store(
        sim,
        r.store,
        spec=image_spec,
        image_dtype=r.image_dtype,
        labels=r.labels,
        rays="all" if r.all_rays else "image",
        on_progress=lambda name, done, _total: on_frames(offset[name] + done),
    )
    for rep in reports:
        skipped = ", ".join(f"{n} {why}" for why, n in sorted(rep.skipped.items())) or "none skipped"
        built = f", {rep.stored} frames, {rep.pairs} pairs, labels {rep.label_source}, {skipped}"
        note(f"sequence {rep.name}: {rep.status}" + (built if rep.status == "built" else ""))
    note(f"store {r.store}; side files (times, poses, imu.csv, manifest; no scans) in {folder}")
    return folder


def drive_table(sim, elapsed_s: float) -> tuple[list[tuple[str, ...]], str]:
    """One row of :data:`DRIVE_HEADERS` per drive, and the line of the totals (``elapsed_s``: the run's time)."""
    from lidarodom.sim.writer import drive_summary

    rows, summaries = [], [drive_summary(d) for d in sim.drives]
    for drive, s in zip(sim.drives, summaries):
        c = drive.config
        rate = "" if c.rotation_hz is None else f" {drive.sensor.rotation_hz:g} Hz"
        areas = ", ".join(f"{a}: {n}" for a, n in s["frames_per_area"].items())
        motion = f"{s['distance_km']:.2f}", f"{s['duration_s'] / 60:.1f}"
        ranges = (
            "{:.0f} .. {:.0f}".format(*s["speed_kmh_range"]),
            "{:+.0f} .. {:+.0f}".format(*s["yaw_rate_degs_range"]),
        )
        rows.append(
            (c.sequence, c.role, drive.scene, drive.sensor.name + rate, str(s["n_frames"]), areas, *motion, *ranges)
        )
    km, minutes = sum(s["distance_km"] for s in summaries), sum(s["duration_s"] for s in summaries) / 60
    frames = sum(s["n_frames"] for s in summaries)
    return rows, f"total {km:.2f} km, {minutes:.1f} min of driving; {frames} frames simulated in {elapsed_s:.1f} s"


def planning_line(request: SimRequest, config) -> str:
    """The line shown while the town and the drives are planned (``config``: :func:`check_request`'s)."""
    sensor = request.sensor or config.sensor
    return f"planning the town and the drives (preset {request.preset}, seed {request.seed}, {sensor}) ..."


def summary_lines(sim, elapsed_s: float, where: Path, *, preview: Path | None = None) -> list[dict | str | None]:
    """What a finished simulation shows: the drives' table (``summary_table``'s arguments), the totals, the
    preview written (if any) and the done line naming ``where`` (the folder or the store) and the frame rate."""
    rows, totals = drive_table(sim, elapsed_s)
    rate = f"{sim.n_frames} frames in {elapsed_s:.1f} s, {sim.n_frames / elapsed_s:.0f} frames/s"
    table = {"title": "simulated drives", "headers": DRIVE_HEADERS, "rows": rows}
    return [table, totals, f"preview: {preview}" if preview else None, f"done: {where}  ({rate})"]
