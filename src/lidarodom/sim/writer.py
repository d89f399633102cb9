"""Write a simulation in the KITTI Odometry layout (plus imu.csv, manifest.json, pcap).

::

    OUT/dataset/sequences/NN/velodyne/NNNNNN.bin   float32 x, y, z, intensity (sensor frame)
    OUT/dataset/sequences/NN/times.txt             scan time (end of sweep) [s], one per line
    OUT/dataset/sequences/NN/calib.txt             P0..P3 and Tr (KITTI sequences 04-10 values)
    OUT/dataset/sequences/NN/imu.csv               t,speed,yaw_rate,speed_true,yaw_rate_true (100 Hz)
    OUT/dataset/sequences/NN/velodyne.pcap         with pcap=True (VLP-16 only)
    OUT/dataset/poses/NN.txt                       cam0 poses relative to frame 0, 3x4 row-major
    OUT/manifest.json                              written last: its presence means "complete"

Poses are those of cam0, as in KITTI, so that the usual conversion
``T_lidar = inv(Tr) @ P @ Tr`` recovers the LiDAR poses.

With ``scans=False`` everything but the scans is written (a drive streamed into
the dataset store keeps these side files: ``lidarodom.sim.to_store``).  Each
sequence's ``fingerprint`` in the manifest hashes its poses, the town and its
first scan, so a later re-simulation can tell whether it reproduces the drive.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lidarodom.geometry import invert_transforms, kitti_line_to_transform
from lidarodom.io_utils import atomic_write_text
from lidarodom.sim.simulate import Drive, SimFrame, Simulation
from lidarodom.sources.kitti import write_kitti_bin
from lidarodom.units import to_kmh

__all__ = ["KITTI_P_04_10", "KITTI_TR_04_10", "drive_fingerprint", "drive_summary", "write_kitti_dataset"]

log = logging.getLogger(__name__)

# Velodyne -> cam0 of KITTI sequences 04-10 (2011_09_30), and their projection matrices.
KITTI_TR_04_10 = (
    "-1.857739385241e-03 -9.999659513510e-01 -8.039975204516e-03 -4.784029760483e-03 "
    "-6.481465826011e-03 8.051860151134e-03 -9.999466081774e-01 -7.337429464231e-02 "
    "9.999773098287e-01 -1.805528627661e-03 -6.496203536139e-03 -3.339968064433e-01"
)
KITTI_P_04_10 = {
    "P0": "7.070912e+02 0 6.018873e+02 0 0 7.070912e+02 1.831104e+02 0 0 0 1 0",
    "P1": "7.070912e+02 0 6.018873e+02 -3.798145e+02 0 7.070912e+02 1.831104e+02 0 0 0 1 0",
    "P2": "7.070912e+02 0 6.018873e+02 4.688783e+01 0 7.070912e+02 1.831104e+02 1.178601e-01 0 0 1 6.203223e-03",
    "P3": "7.070912e+02 0 6.018873e+02 -3.334597e+02 0 7.070912e+02 1.831104e+02 1.930130e+00 0 0 1 3.318498e-03",
}


def _write_text(path: Path, text: str) -> None:
    atomic_write_text(path, text)


def tr_matrix() -> np.ndarray:
    """KITTI's ``Tr`` (Velodyne -> cam0) as a 4x4."""
    return kitti_line_to_transform(np.array(KITTI_TR_04_10.split(), float))


def cam0_poses(T_world_lidar: np.ndarray) -> np.ndarray:
    """KITTI poses (cam0 of frame i in cam0 of frame 0) from LiDAR poses: Tr T_0^-1 T_i Tr^-1."""
    tr = tr_matrix()
    rel = invert_transforms(T_world_lidar[0]) @ T_world_lidar
    # A true inverse: KITTI's Tr is orthonormal only to about 1e-7.
    return tr @ rel @ np.linalg.inv(tr)


def drive_summary(drive: Drive) -> dict:
    """Size and motion ranges of a drive (for the manifest and the CLI summary)."""
    st = drive.trajectory.sample(drive.instruments.t)
    areas, counts = np.unique(drive.frame_areas, return_counts=True)
    return {
        "n_frames": int(drive.config.n_frames),
        "duration_s": round(float(drive.frame_times[-1] - drive.frame_times[0] + drive.sensor.sweep_period_s), 3),
        "distance_km": round(drive.distance_m / 1000.0, 4),
        "speed_kmh_range": [round(float(to_kmh(st["speed"].min())), 2), round(float(to_kmh(st["speed"].max())), 2)],
        "yaw_rate_degs_range": [
            round(float(np.degrees(st["yaw_rate"].min())), 2),
            round(float(np.degrees(st["yaw_rate"].max())), 2),
        ],
        "frames_per_area": {str(a): int(c) for a, c in zip(areas, counts)},
    }


# Bump on any change of what the simulator renders that the poses, the town and the first
# scan would not show (traffic, pedestrians, noise on later frames).
SIM_VERSION = "2026-12-14.2 (pedestrians within 2.5 m of the sensor not drawn)"


def drive_fingerprint(sim: Simulation, index: int) -> str:
    """A hash of drive ``index``: :data:`SIM_VERSION`, its sensor poses, the town's geometry and its first scan.

    Re-simulating the same configuration with the same simulator code gives the same
    fingerprint; a changed route planner, town or sensor model gives another one.
    """
    drive = sim.drives[index]
    h = hashlib.sha1(SIM_VERSION.encode())
    h.update(np.round(drive.T_world_lidar, 6).tobytes())
    h.update(np.round(drive.world.vertices, 4).astype(np.float64).tobytes())
    h.update(np.round(sim.render(index, 0).points.astype(np.float64), 4).tobytes())
    return h.hexdigest()[:16]


def _area_segments(areas: np.ndarray) -> list[dict]:
    """Runs of frames in one area: [{"area": "A", "first": 0, "last": 424}, ...]."""
    change = np.flatnonzero(areas[1:] != areas[:-1]) + 1
    starts, ends = np.r_[0, change], np.r_[change, len(areas)] - 1
    return [{"area": str(areas[a]), "first": int(a), "last": int(b)} for a, b in zip(starts, ends)]


def _write_sequence_files(seq_dir: Path, pose_file: Path, drive: Drive) -> None:
    _write_text(seq_dir / "times.txt", "".join(f"{t:.6e}\n" for t in drive.frame_times))
    calib = "".join(f"{k}: {v}\n" for k, v in KITTI_P_04_10.items()) + f"Tr: {KITTI_TR_04_10}\n"
    _write_text(seq_dir / "calib.txt", calib)
    P = cam0_poses(drive.T_world_lidar)[:, :3, :].reshape(len(drive.frame_times), 12)
    _write_text(pose_file, "".join(" ".join(f"{v:.9e}" for v in row) + "\n" for row in P))
    table = drive.instruments.as_table()
    lines = ["t,speed,yaw_rate,speed_true,yaw_rate_true\n"]
    lines += [f"{r[0]:.2f},{r[1]:.6f},{r[2]:.7f},{r[3]:.6f},{r[4]:.7f}\n" for r in table]
    _write_text(seq_dir / "imu.csv", "".join(lines))


def _write_drive(
    sim: Simulation, index: int, out: Path, pcap: bool, scans: bool, on_frame: Callable[[SimFrame], None] | None
) -> dict:
    """Render and write one drive (one sequence); returns its manifest entry."""
    drive = sim.drives[index]
    seq = drive.config.sequence
    seq_dir = out / "dataset" / "sequences" / seq
    seq_dir.mkdir(parents=True, exist_ok=True)
    if scans:
        _write_scans(sim, index, seq_dir, pcap, on_frame)
    _write_sequence_files(seq_dir, out / "dataset" / "poses" / f"{seq}.txt", drive)
    return {
        "sequence": seq,
        "role": drive.config.role,
        "scene": drive.scene,
        "sensor": drive.sensor.name,
        "rotation_hz": drive.sensor.rotation_hz,
        "sweep_period_s": drive.sensor.sweep_period_s,
        "mount": {
            "height_m": drive.sensor.mount_height_m if drive.mount.height_m is None else drive.mount.height_m,
            "pitch_deg": drive.mount.pitch_deg,
            "roll_deg": drive.mount.roll_deg,
        },
        **drive_summary(drive),
        "area_segments": _area_segments(drive.frame_areas),
        "frame_areas": "".join(drive.frame_areas.tolist()),
        "fingerprint": drive_fingerprint(sim, index),
    }


def _write_scans(
    sim: Simulation, index: int, seq_dir: Path, pcap: bool, on_frame: Callable[[SimFrame], None] | None
) -> None:
    (seq_dir / "velodyne").mkdir(parents=True, exist_ok=True)
    pcap_writer = None
    if pcap:
        from lidarodom.sim.pcap import Vlp16PcapWriter

        pcap_writer = Vlp16PcapWriter(seq_dir / "velodyne.pcap")
    try:
        for frame in sim.iter_frames(index):
            # In place, not through a temporary file: the folder counts as complete only
            # once manifest.json is written (removed at the start of a run, written last).
            write_kitti_bin(seq_dir / "velodyne" / f"{frame.index:06d}.bin", frame.points, atomic=False)
            if pcap_writer is not None:
                pcap_writer.write_sweep(frame.sweep)
            if on_frame is not None:
                on_frame(frame)
    finally:
        if pcap_writer is not None:
            pcap_writer.close()
    n_frames = sim.drives[index].config.n_frames
    for stale in (seq_dir / "velodyne").glob("*.bin"):  # left over from a longer earlier run
        if not stale.stem.isdigit() or int(stale.stem) >= n_frames:
            stale.unlink()


SIM_MARKER = ".lidarodom-sim"  # written first: a killed simulation's folder is still recognised


def check_sim_folder(out: Path, *, force: bool = False) -> None:
    """ValueError unless ``out`` is new, empty or a simulator output (``force``: any folder)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder")
    if force or not out.is_dir() or (out / SIM_MARKER).is_file():
        return
    names = sorted(p.name for p in out.iterdir())
    if not names:
        return
    manifest = out / "manifest.json"
    if manifest.is_file():
        try:
            if json.loads(manifest.read_text()).get("generator") == "lidarodom.sim":
                return
        except (ValueError, AttributeError, OSError):
            pass
    raise ValueError(
        f"--out {out}: exists and is not a lidarodom simulation (it holds {', '.join(names[:4])}); "
        "its files would be overwritten. Choose a new --out, or pass --force"
    )


def write_kitti_dataset(
    sim: Simulation,
    out: str | os.PathLike,
    *,
    pcap: bool = False,
    scans: bool = True,
    on_frame: Callable[[SimFrame], None] | None = None,
    force: bool = False,
) -> dict:
    """Simulate every frame and write the dataset under ``out``; returns the manifest.

    ``on_frame(frame)`` is called after each frame is written (progress bars).
    ``scans=False`` writes times, calib, poses, imu.csv and the manifest only (no
    rendering): the side files of a drive streamed into the dataset store.
    ``out`` must be new, empty or an earlier simulation (``force``: any folder), so a
    real dataset is never overwritten.
    """
    out = Path(out)
    check_sim_folder(out, force=force)
    if pcap and not scans:
        raise ValueError("pcap=True needs the scans (scans=True)")
    if pcap and any(d.sensor.n_beams != 16 for d in sim.drives):
        raise ValueError(f"--pcap needs the VLP-16 (16 beams), not {', '.join(sorted(set(sim.sensors)))}")
    if pcap:  # before anything is written
        from lidarodom.sim.pcap import check_pcap_rate

        for d in sim.drives:
            check_pcap_rate(d.sensor, f"sequence {d.config.sequence}")
    out.mkdir(parents=True, exist_ok=True)
    _write_text(out / SIM_MARKER, "written by lidarodom simulate\n")
    manifest_path = out / "manifest.json"
    if manifest_path.exists():
        manifest_path.unlink()  # a re-run must not look complete until it is
    (out / "dataset" / "poses").mkdir(parents=True, exist_ok=True)
    sequences = [_write_drive(sim, i, out, pcap, scans, on_frame) for i in range(len(sim.drives))]
    periods = {d.sensor.sweep_period_s for d in sim.drives}  # each sequence has its own; one here if all agree
    manifest = {
        "format": "kitti_odometry",
        "generator": "lidarodom.sim",
        "seed": sim.config.seed,
        "preset": sim.config.preset,
        "sensor": sim.sensor.name if sim.sensor is not None else "mixed",
        "scan_time": "end of sweep",
        "sweep_period_s": periods.pop() if len(periods) == 1 else None,  # None: see each sequence's
        "motion_distortion": sim.config.lidar.motion_distortion,
        "scans": "velodyne/*.bin" if scans else "none (streamed into a dataset store)",
        "imu_columns": ["t", "speed", "yaw_rate", "speed_true", "yaw_rate_true"],
        "town_triangles": int(sim.world.n_triangles) if sim.world is not None else 0,
        "sequences": sequences,
        "config": sim.config.model_dump(mode="json"),
    }
    _write_text(manifest_path, json.dumps(manifest, indent=1))
    log.info("wrote %d frames%s to %s", sim.n_frames, "" if scans else " (side files only, no scans)", out)
    return manifest
