"""The simulation: a town, drives through it, and the LiDAR frames of each drive, streamed.

:func:`iter_frames` (or :meth:`Simulation.iter_frames`) yields one
:class:`SimFrame` per scan without touching the disk, so a long drive can go
straight into the dataset store; :mod:`lidarodom.sim.writer` writes the same
frames in the KITTI Odometry layout.  Every random draw comes from a
generator seeded by (seed, purpose, drive, frame), so the same configuration
gives the same frames in any order of consumption.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.geometry import transform_from_xy_yaw
from lidarodom.sensors import SensorModel, get_sensor
from lidarodom.sim.instruments import InstrumentConfig, InstrumentStreams, measure
from lidarodom.sim.lidar import LidarConfig, LidarSweep, sweep
from lidarodom.sim.network import StreetNetwork, TownConfig
from lidarodom.sim.raycast import RayCaster
from lidarodom.sim.traffic import Traffic, TrafficConfig
from lidarodom.sim.vehicle import DriveStyle, Trajectory, plan_trajectory, random_walk
from lidarodom.sim.world import World, build_world

__all__ = ["Drive", "DriveConfig", "SimConfig", "SimFrame", "Simulation", "iter_frames"]

log = logging.getLogger(__name__)

_WORLD, _ROUTE, _TRAFFIC, _LIDAR, _INSTR = range(5)  # purposes of the random streams


class DriveConfig(BaseModel):
    """One drive = one KITTI sequence."""

    model_config = ConfigDict(extra="forbid")

    sequence: str = Field("00", pattern=r"^\d{2}$")
    role: Literal["train", "test"] = "train"
    n_frames: int = Field(100, ge=2)
    areas: Literal["A", "B", "AB"] = Field("A", description="AB: first in A, then across to B")
    fraction_in_a: float = Field(0.55, gt=0, lt=1, description="for AB: share of the time in A")
    skip_s: float = Field(0.0, ge=0, description="start recording at least this long after the car set off")
    style: DriveStyle = Field(default_factory=DriveStyle)


class SimConfig(BaseModel):
    """Everything that defines a simulation (the presets are instances of it)."""

    model_config = ConfigDict(extra="forbid")

    seed: int = Field(0, ge=0)
    preset: str = "custom"
    sensor: str = "vlp16"
    town: TownConfig = Field(default_factory=TownConfig)
    drives: list[DriveConfig] = Field(default_factory=lambda: [DriveConfig()])
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    instruments: InstrumentConfig = Field(default_factory=InstrumentConfig)
    traffic: TrafficConfig = Field(default_factory=TrafficConfig)


@dataclass
class SimFrame:
    """One scan and its ground truth."""

    sequence: str
    index: int
    role: str  # "train" | "test"
    area: str  # "A" | "B"
    time_s: float  # scan time = end of the sweep, from the start of the drive
    points: np.ndarray  # float32 (N, 4): x, y, z in the sensor frame, intensity in [0, 1]
    T_world_lidar: np.ndarray  # (4, 4) sensor pose at the scan time
    speed: float  # true speed [m/s] at the scan time
    yaw_rate: float  # true yaw rate [rad/s] at the scan time
    sweep: LidarSweep = field(repr=False)  # column-wise raw data (for the pcap writer)


@dataclass
class Drive:
    """A planned drive: its trajectory, frame times, areas and instrument streams."""

    config: DriveConfig
    trajectory: Trajectory
    frame_times: np.ndarray  # (n_frames,) scan times
    frame_areas: np.ndarray  # (n_frames,) "A" | "B"
    T_world_lidar: np.ndarray  # (n_frames, 4, 4)
    instruments: InstrumentStreams
    traffic: Traffic

    @property
    def distance_m(self) -> float:
        s = self.trajectory.sample(self.frame_times[[0, -1]])["s"]
        return float(s[1] - s[0])


def _rng(seed: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng([seed, *keys])


def _route_for(net: StreetNetwork, cfg: DriveConfig, length_m: float, length_a_m: float, rng) -> list[int]:
    """Node list for a drive: a walk in A, in B, or ``length_a_m`` in A then along the link into B."""
    turn = cfg.style.turn_weight
    if cfg.areas in ("A", "B"):
        return random_walk(
            net, int(rng.choice(net.nodes_in(cfg.areas))), length_m, rng, areas=(cfg.areas,), turn_weight=turn
        )
    link = net.link_nodes
    b_rng = np.random.default_rng(rng.integers(2**63))  # the B part does not depend on the A part's length
    a_part = _walk_to_link(net, length_a_m, rng, turn)
    walk_b = random_walk(net, link[-1], length_m, b_rng, areas=("B",), turn_weight=turn, previous=link[-2])
    return a_part + link[1:-1] + walk_b


def _walk_to_link(net: StreetNetwork, length_a_m: float, rng, turn: float) -> list[int]:
    """A random drive of about ``length_a_m`` in A that ends where the link road starts.

    It is drawn backwards from the link road, each step to a street that may
    legally lead into the last one and never the street just taken, so the
    drive has neither a U-turn nor a loop back to reach the link, and its
    length follows ``length_a_m`` closely (which keeps the A share on target).
    """
    into = {n: [] for n in net.out}  # node -> nodes with a legal street into it
    for a, exits in net.out.items():
        for b, _ in exits:
            into[b].append(a)
    route, dist = [net.link_nodes[0]], 0.0
    after = net.link_nodes[1]  # the drive goes on from the link node to here
    while dist < length_a_m:
        here = route[-1]
        options = [m for m in into[here] if net.node_area[m] == "A" and m != after]
        if not options:
            break
        u_out = net.xy[after] - net.xy[here]
        straight = [
            (net.xy[here] - net.xy[m]) @ u_out / (np.linalg.norm(net.xy[here] - net.xy[m]) * np.linalg.norm(u_out))
            > 0.8
            for m in options
        ]
        weights = np.where(straight, 1.0, turn)
        m = int(options[int(rng.choice(len(options), p=weights / weights.sum()))])
        dist += float(np.linalg.norm(net.xy[here] - net.xy[m]))
        route.append(m)
        after = here
    return route[::-1]


def _plan_route(
    world: World, cfg: DriveConfig, sim: SimConfig, index: int, record_s: float
) -> tuple[Trajectory, float]:
    """A trajectory long enough to record ``record_s`` seconds, and the time recording starts.

    For an AB drive the A part is lengthened until the car reaches B no
    earlier than its share of the recording, and the recording then starts
    late enough that A takes exactly that share.
    """
    net = world.network
    length = (cfg.skip_s + record_s) * 7.0 + 200.0
    length_a = cfg.fraction_in_a * record_s * 6.0
    for _attempt in range(12):
        rng = _rng(sim.seed, _ROUTE, index)
        traj = plan_trajectory(net, _route_for(net, cfg, length, length_a, rng), cfg.style, rng)
        start = cfg.skip_s
        if cfg.areas == "AB":
            t = np.arange(start, traj.duration, 0.1)
            in_b = np.flatnonzero(traj.sample(t)["x"] >= net.x_split)
            t_cross = t[in_b[0]] if in_b.size else np.inf
            start = t_cross - cfg.fraction_in_a * record_s
            if start < cfg.skip_s:  # the A part is too short for its share
                length_a *= 1.5
                continue
        if traj.duration >= start + record_s:
            return traj, float(start)
        length *= 1.6
    raise RuntimeError(
        f"could not plan a drive of {record_s:.0f} s for sequence {cfg.sequence} "
        f"(areas {cfg.areas}): the route stayed too short"
        + (" to reach B after its share of A" if cfg.areas == "AB" else "")
    )


def plan_drive(world: World, cfg: DriveConfig, sim: SimConfig, index: int, sensor: SensorModel) -> Drive:
    """Route, trajectory, frame times, instruments and traffic of one drive."""
    period = 1.0 / sensor.rotation_hz
    duration = cfg.n_frames * period
    traj, start = _plan_route(world, cfg, sim, index, duration + period)
    traj.t = traj.t - start  # recording time 0 = start s into the drive
    traj.traffic_stops = [(s, t0 - start, t1 - start) for s, t0, t1 in traj.traffic_stops]
    times = period * np.arange(1, cfg.n_frames + 1)
    st = traj.sample(times)
    poses = transform_from_xy_yaw(st["x"], st["y"], st["yaw"], sensor.mount_height_m)
    instruments = measure(traj, float(times[-1]), sim.instruments, _rng(sim.seed, _INSTR, index))
    traffic = Traffic(world, sim.traffic, traj, float(times[-1]) + 1.0, _rng(sim.seed, _TRAFFIC, index))
    traffic.prepare(times - period / 2)
    return Drive(cfg, traj, times, world.network.area_of_xy(st["x"]), poses, instruments, traffic)


class Simulation:
    """A built town plus planned drives; frames are rendered on demand."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.sensor = get_sensor(config.sensor)
        sequences = [d.sequence for d in config.drives]
        if len(set(sequences)) != len(sequences):
            raise ValueError(f"sequence ids must be unique, got {sequences}")
        self.world = build_world(config.town, int(np.random.SeedSequence([config.seed, _WORLD]).generate_state(1)[0]))
        self._static = RayCaster(self.world.vertices, self.world.faces, self.world.materials)
        self.drives = [plan_drive(self.world, d, config, i, self.sensor) for i, d in enumerate(config.drives)]
        log.info("town of %d triangles, %d drives", self.world.n_triangles, len(self.drives))

    @property
    def n_frames(self) -> int:
        return sum(d.config.n_frames for d in self.drives)

    def render(self, drive_index: int, frame: int) -> SimFrame:
        """Simulate scan ``frame`` of drive ``drive_index``."""
        drive = self.drives[drive_index]
        t_end = float(drive.frame_times[frame])
        traj = drive.trajectory

        def pose_at(times):
            st = traj.sample(times)
            return st["x"], st["y"], st["yaw"]

        period = 1.0 / self.sensor.rotation_hz
        xy = drive.T_world_lidar[frame, :2, 3]
        dynamic = drive.traffic.caster_at(t_end - period / 2, xy)
        rng = _rng(self.config.seed, _LIDAR, drive_index, frame)
        sw = sweep(self.sensor, self.config.lidar, pose_at, [self._static, dynamic], t_end, rng)
        st = traj.sample(np.array([t_end]))
        return SimFrame(
            sequence=drive.config.sequence,
            index=frame,
            role=drive.config.role,
            area=str(drive.frame_areas[frame]),
            time_s=t_end,
            points=sw.points(),
            T_world_lidar=drive.T_world_lidar[frame],
            speed=float(st["speed"][0]),
            yaw_rate=float(st["yaw_rate"][0]),
            sweep=sw,
        )

    def iter_frames(self, drive_index: int | None = None) -> Iterator[SimFrame]:
        """All frames of one drive (or of all drives, in order)."""
        indices = range(len(self.drives)) if drive_index is None else [drive_index]
        for i in indices:
            for k in range(self.drives[i].config.n_frames):
                yield self.render(i, k)


def iter_frames(config: SimConfig) -> Iterator[SimFrame]:
    """Stream every frame of every drive of ``config`` (no files written)."""
    yield from Simulation(config).iter_frames()
