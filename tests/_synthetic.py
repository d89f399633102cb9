"""Small synthetic recordings for the source, store and dataset tests (written by the tests)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lidarodom.geometry import invert_transforms, transform_from_xy_yaw
from lidarodom.sensors import VLP16
from lidarodom.sources.kitti import write_kitti_bin

# Tr of KITTI sequences 04-10 (T_cam0_velo), so pose labels go through a real extrinsic.
KITTI_TR = np.array(
    [
        -1.857739385241e-03,
        -9.999659513510e-01,
        -8.039975204516e-03,
        -4.784029760483e-03,
        -6.481465826011e-03,
        8.051860151134e-03,
        -9.999466081774e-01,
        -7.337429464231e-02,
        9.999773098287e-01,
        -1.805528627661e-03,
        -6.496203536139e-03,
        -3.339968064433e-01,
    ]
)


def synthetic_scan(seed: int, n_az: int = 450) -> np.ndarray:
    """A deterministic pseudo-random scan: float32 (N, 4) on 8 rows between +3 and -11 degrees."""
    rng = np.random.default_rng(seed)
    az = np.radians(np.linspace(0, 360, n_az, endpoint=False) + rng.uniform(0, 0.8))
    el = np.radians(np.arange(3, -12, -2))
    az, el = np.meshgrid(az, el)
    r = rng.uniform(3.0, 60.0, az.shape)
    pts = np.stack(
        [r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el), rng.uniform(0, 1, az.shape)], axis=-1
    ).reshape(-1, 4)
    return pts.astype(np.float32)


def arc_motion(n: int, dt: float, speed: float, yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) and LiDAR poses (n, 4, 4) of a constant-speed, constant-yaw-rate drive."""
    t = np.arange(n) * dt
    yaw = yaw_rate * t
    if abs(yaw_rate) < 1e-12:
        x, y = speed * t, np.zeros(n)
    else:
        x, y = speed / yaw_rate * np.sin(yaw), speed / yaw_rate * (1 - np.cos(yaw))
    return t, transform_from_xy_yaw(x, y, yaw)


def expected_pose_labels(dt: float, speed: float, yaw_rate: float) -> tuple[float, float]:
    """Labels from poses on an arc: chord length / dt and the yaw rate."""
    if abs(yaw_rate) < 1e-12:
        return speed, 0.0
    return 2 * speed / yaw_rate * np.sin(yaw_rate * dt / 2) / dt, yaw_rate


def write_kitti_sequence(
    root: Path,
    name: str = "00",
    n: int = 12,
    *,
    dt: float = 0.1,
    speed: float = 10.0,
    yaw_rate: float = 0.2,
    imu: bool = False,
    with_tr: bool = True,
    missing: tuple[int, ...] = (),
    n_poses: int | None = None,
) -> Path:
    """A KITTI odometry sequence under ROOT/dataset; returns the sequence folder."""
    seq = root / "dataset" / "sequences" / name
    (seq / "velodyne").mkdir(parents=True, exist_ok=True)
    t, T_lidar = arc_motion(n, dt, speed, yaw_rate)
    for k in range(n):
        if k not in missing:
            write_kitti_bin(seq / "velodyne" / f"{k:06d}.bin", synthetic_scan(1000 * int(name) + k))
    np.savetxt(seq / "times.txt", t, fmt="%.6e")
    lines = [f"P0: {' '.join(['0'] * 12)}"]
    if with_tr:
        lines.append("Tr: " + " ".join(f"{v:.12e}" for v in KITTI_TR))
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    Tr = np.eye(4)
    Tr[:3, :4] = KITTI_TR.reshape(3, 4)
    P = Tr @ T_lidar @ invert_transforms(Tr)  # cam0 poses: T_lidar = inv(Tr) P Tr
    (root / "dataset" / "poses").mkdir(parents=True, exist_ok=True)
    np.savetxt(root / "dataset" / "poses" / f"{name}.txt", P[: n_poses or n, :3, :4].reshape(-1, 12), fmt="%.12e")
    if imu:
        ti = np.arange(0, t[-1] + 0.05, 0.01)
        # the simulator's columns: instruments, then the noise-free truth
        rows = np.stack(
            [
                ti,
                np.full_like(ti, speed),
                np.full_like(ti, yaw_rate),
                np.full_like(ti, speed + 0.5),
                np.full_like(ti, yaw_rate + 0.01),
            ],
            axis=1,
        )
        np.savetxt(
            seq / "imu.csv",
            rows,
            delimiter=",",
            header="t,speed,yaw_rate,speed_true,yaw_rate_true",
            comments="",
            fmt="%.6f",
        )
    return seq


def write_manifest(root: Path, sequences: dict[str, dict]) -> None:
    """The simulator's manifest.json (lidarodom.sim.writer): a list of sequences, each with its
    role and ``frame_areas``, one character per frame."""
    entries = [
        {"sequence": name, "role": e["role"], "frame_areas": "".join(e["areas"])} for name, e in sequences.items()
    ]
    (root / "manifest.json").write_text(
        json.dumps(
            {
                "format": "kitti_odometry",
                "generator": "lidarodom.sim",
                "seed": 0,
                "sensor": "hdl64e",
                "sequences": entries,
            }
        )
    )


FIRING_DT = 2.304e-6  # VLP-16 manual: one laser every 2.304 us, 16 per 55.296 us sequence
SEQUENCE_DT = 55.296e-6
STEP_DEG = 0.2  # azimuth per firing sequence at 10 Hz
# VLP-16 manual, per-laser vertical offset of the beam origin [mm], applied by decoders
VERTICAL_CORRECTION_MM = np.array(
    [11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7, -11.2]
)


def known_vlp16_scan(n_sequences: int, seed: int = 0):
    """Firing table (ranges, azimuths, times) and the points it describes (firing order)."""
    rng = np.random.default_rng(seed)
    cols = np.arange(n_sequences)
    az_vel = (cols * STEP_DEG + 0.05) % 360.0  # Velodyne azimuth: clockwise from forward
    ranges = np.round(rng.uniform(2.0, 15.0, (n_sequences, 16)) / 0.002) * 0.002  # the format's 2 mm
    # each laser fires a little later, so a little further round: the manual's precise azimuth
    alpha = az_vel[:, None] + STEP_DEG * np.arange(16)[None] * FIRING_DT / SEQUENCE_DT
    a = np.radians(-alpha)  # counter-clockwise from x
    el = np.radians(np.asarray(VLP16.beam_elevations_deg, float))[None]
    pts = np.stack(
        [
            ranges * np.cos(el) * np.cos(a),
            ranges * np.cos(el) * np.sin(a),
            ranges * np.sin(el) + VERTICAL_CORRECTION_MM[None] / 1000.0,
        ],
        axis=-1,
    )
    return ranges, az_vel, cols * SEQUENCE_DT, pts.reshape(-1, 3)
