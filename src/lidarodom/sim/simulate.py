"""The simulation: a town, drives through it, and the LiDAR frames of each drive, streamed.

:func:`iter_frames` (or :meth:`Simulation.iter_frames`) yields one
:class:`SimFrame` per scan without touching the disk, so a long drive can go
straight into the dataset store; :mod:`lidarodom.sim.writer` writes the same
frames in the KITTI Odometry layout.  Every random draw comes from a
generator seeded by (seed, purpose, drive, frame), so the same configuration
gives the same frames in any order of consumption.

A drive runs in the simulation's town (``DriveConfig.road = None``) or on a
road of its own (:mod:`lidarodom.sim.roads`: highway, rural road, avenue, fields,
suburb, car park); it may carry its own sensor, mount (height, pitch, roll) and
sensor faults (``DriveConfig.sensor``, ``mount``, ``lidar``) and turn its sensor at
a rate of its own (``DriveConfig.rotation_hz``, 5-20 Hz: one scan per revolution).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal, cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_serializer

from lidarodom.geometry import transform_from_xy_yaw
from lidarodom.sensors import SensorModel, get_sensor
from lidarodom.sim.instruments import InstrumentConfig, InstrumentStreams, measure
from lidarodom.sim.lidar import (
    LidarConfig,
    LidarSweep,
    SensorMount,
    SweepRays,
    mount_rotation,
    sensor_at_rate,
    sweep,
    sweep_rays,
)
from lidarodom.sim.raycast import RayCaster
from lidarodom.sim.roads import RoadConfig, RoadTraffic, RoadWorld, build_road, default_length
from lidarodom.sim.streets import StreetNetwork, TownConfig
from lidarodom.sim.traffic import Traffic, TrafficConfig
from lidarodom.sim.vehicle import DriveStyle, Trajectory, plan_trajectory, random_walk
from lidarodom.sim.world import World, build_world
from lidarodom.sources.base import ROTATION_HZ_RANGE

__all__ = ["Drive", "DriveConfig", "SimConfig", "SimFrame", "Simulation", "iter_frames"]

log = logging.getLogger(__name__)

_WORLD, _ROUTE, _TRAFFIC, _LIDAR, _INSTR, _ROAD = range(6)  # purposes of the random streams


class DriveConfig(BaseModel):
    """One drive = one KITTI sequence."""

    model_config = ConfigDict(extra="forbid")

    sequence: str = Field("00", pattern=r"^\d{2}$")
    role: Literal["train", "val", "test"] = "train"
    n_frames: int = Field(100, ge=2)
    areas: Literal["A", "B", "AB"] = Field("A", description="AB: first in A, then across to B")
    fraction_in_a: float = Field(0.55, gt=0, lt=1, description="for AB: share of the time in A")
    skip_s: float = Field(0.0, ge=0, description="start recording at least this long after the car set off")
    style: DriveStyle = Field(default_factory=DriveStyle)
    road: RoadConfig | None = Field(None, description="None: drive in the town; else on a road of this kind")
    sensor: str | None = Field(None, description="None: the simulation's sensor")
    mount: SensorMount | None = Field(None, description="None: level, at the sensor's typical height")
    lidar: LidarConfig | None = Field(None, description="None: the simulation's lidar settings (noise, faults)")
    rotation_hz: float | None = Field(
        None,
        ge=ROTATION_HZ_RANGE[0],
        le=ROTATION_HZ_RANGE[1],
        description="scans per second (5-20); None: the sensor's own (10 Hz); the azimuth step scales with it",
    )

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # A drive at its sensor's own rate dumps as before the field existed, so the configs
        # of the older presets, their hashes and their stores' side-file folders are unchanged.
        out = handler(self)
        if out.get("rotation_hz", 0) is None:
            del out["rotation_hz"]
        return out


class SimConfig(BaseModel):
    """Everything that defines a simulation (the presets are instances of it)."""

    model_config = ConfigDict(extra="forbid")

    seed: int = Field(0, ge=0)
    preset: str = "custom"
    sensor: str = Field("vlp16", description="the drives' sensor; 'mixed' when every drive names its own")
    town: TownConfig = Field(default_factory=TownConfig)
    drives: list[DriveConfig] = Field(default_factory=lambda: [DriveConfig()])
    lidar: LidarConfig = Field(default_factory=LidarConfig)
    instruments: InstrumentConfig = Field(default_factory=InstrumentConfig)
    traffic: TrafficConfig = Field(default_factory=TrafficConfig)


@dataclass
class SimFrame:
    """One scan and its ground truth.

    It reads as a :class:`lidarodom.sources.base.Frame` too: ``points``, ``t`` (= ``time_s``)
    and ``frame`` (= ``index``), so code written for a reader's frames takes a simulated one.
    """

    sequence: str
    index: int
    role: str  # "train" | "val" | "test"
    area: str  # "A" | "B" in the town; a road's letter (H, R, T, F, S, P: see roads.AREA_LETTER)
    time_s: float  # scan time = end of the sweep, from the start of the drive
    points: np.ndarray  # float32 (N, 4): x, y, z in the sensor frame, intensity in [0, 1]
    T_world_lidar: np.ndarray  # (4, 4) sensor pose at the scan time
    speed: float  # true speed [m/s] at the scan time
    yaw_rate: float  # true yaw rate [rad/s] at the scan time
    sweep: LidarSweep = field(repr=False)  # column-wise raw data (for the pcap writer)

    @property
    def t(self) -> float:
        """The scan time [s] (end of sweep), as :class:`~lidarodom.sources.base.Frame` names it."""
        return self.time_s

    @property
    def frame(self) -> int:
        """The frame number, as :class:`~lidarodom.sources.base.Frame` names it."""
        return self.index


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
    sensor: SensorModel
    mount: SensorMount
    lidar: LidarConfig
    world: World | RoadWorld
    caster: RayCaster | None = field(default=None, repr=False)

    @property
    def scene(self) -> str:
        """``town`` or the kind of its road (``highway``, ``rural``, ...)."""
        return self.world.config.kind if isinstance(self.world, RoadWorld) else "town"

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
    into: dict[int, list[int]] = {n: [] for n in net.out}  # node -> nodes with a legal street into it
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


def _plan_on_road(
    road: RoadConfig, cfg: DriveConfig, sim: SimConfig, index: int, record_s: float
) -> tuple[RoadWorld, Trajectory]:
    """A road of kind ``road`` (the drive's) long enough for ``record_s`` seconds after ``skip_s``."""
    seconds = cfg.skip_s + record_s + cfg.style.start_dwell_s + 10.0
    length = road.length_m or default_length(road.kind, seconds, cfg.style.street_speed_kmh[1] / 3.6)
    for attempt in range(6):
        world = build_road(road, length, _rng(sim.seed, _ROAD, index, attempt))
        traj = world.plan(cfg.style, _rng(sim.seed, _ROUTE, index, attempt))
        if traj.duration >= cfg.skip_s + record_s:
            return world, traj
        length *= 1.5
    raise RuntimeError(f"could not plan a drive of {record_s:.0f} s on a {road.kind} road (sequence {cfg.sequence})")


def sensor_poses(state: dict, height: float, mount: SensorMount | None) -> np.ndarray:
    """T_world_lidar (n, 4, 4) from vehicle states (x, y, yaw and, on a grade, z and pitch) and the mount."""
    if "z" not in state and (mount is None or not mount.tilted):
        return transform_from_xy_yaw(state["x"], state["y"], state["yaw"], height)
    n = len(state["x"])
    z = state.get("z", np.zeros(n))
    pitch = state.get("pitch", np.zeros(n))
    cy, sy, cp, sp = np.cos(state["yaw"]), np.sin(state["yaw"]), np.cos(pitch), np.sin(pitch)
    T = np.zeros((n, 4, 4))
    T[:, 0, :3] = np.c_[cy * cp, -sy, cy * sp]
    T[:, 1, :3] = np.c_[sy * cp, cy, sy * sp]
    T[:, 2, :3] = np.c_[-sp, np.zeros(n), cp]
    T[:, :3, 3] = np.c_[state["x"], state["y"], z] + T[:, :3, 2] * height
    T[:, 3, 3] = 1.0
    if mount is not None and mount.tilted:
        T[:, :3, :3] = T[:, :3, :3] @ mount_rotation(mount)
    return T


def plan_drive(world: World | None, cfg: DriveConfig, sim: SimConfig, index: int, sensor: SensorModel) -> Drive:
    """Route, trajectory, frame times, instruments and traffic of one drive."""
    period = 1.0 / sensor.rotation_hz
    duration = cfg.n_frames * period
    scene: World | RoadWorld
    if cfg.road is None:
        if world is None:
            raise ValueError(f"drive {cfg.sequence}: a drive in the town needs the town (world is None)")
        traj, start = _plan_route(world, cfg, sim, index, duration + period)
        scene = world
    else:
        scene, traj = _plan_on_road(cfg.road, cfg, sim, index, duration + period)
        start = cfg.skip_s
    traj.t = traj.t - start  # recording time 0 = start s into the drive
    traj.traffic_stops = [(s, t0 - start, t1 - start) for s, t0, t1 in traj.traffic_stops]
    times = period * np.arange(1, cfg.n_frames + 1)
    st = traj.sample(times)
    mount = cfg.mount or SensorMount()
    height = sensor.mount_height_m if mount.height_m is None else mount.height_m
    poses = sensor_poses(st, height, mount)
    instruments = measure(traj, float(times[-1]), sim.instruments, _rng(sim.seed, _INSTR, index))
    traffic: Traffic
    if isinstance(scene, World):
        traffic = Traffic(scene, sim.traffic, traj, float(times[-1]) + 1.0, _rng(sim.seed, _TRAFFIC, index))
        areas = scene.network.area_of_xy(st["x"])
    else:
        traffic = RoadTraffic(scene, traj, float(times[-1]) + 1.0, _rng(sim.seed, _TRAFFIC, index))
        areas = scene.area_of_xy(st["x"])
    traffic.prepare(times - period / 2)
    lidar = cfg.lidar or sim.lidar
    return Drive(cfg, traj, times, areas, poses, instruments, traffic, sensor, mount, lidar, scene)


class Simulation:
    """A built town plus planned drives; frames are rendered on demand."""

    def __init__(self, config: SimConfig) -> None:
        self.config = config
        sequences = [d.sequence for d in config.drives]
        if len(set(sequences)) != len(sequences):
            raise ValueError(f"sequence ids must be unique, got {sequences}")
        if config.sensor == "mixed":
            if any(d.sensor is None for d in config.drives):
                raise ValueError("sensor 'mixed' needs every drive to name its own sensor")
            self.sensor = None
        else:
            self.sensor = get_sensor(config.sensor)
        self.world, self._static = None, None
        if any(d.road is None for d in config.drives):  # the town, built once for all its drives
            seed = int(np.random.SeedSequence([config.seed, _WORLD]).generate_state(1)[0])
            self.world = build_world(config.town, seed)
            self._static = RayCaster(self.world.vertices, self.world.faces, self.world.materials)
        self.drives = []
        for i, d in enumerate(config.drives):
            own = get_sensor(d.sensor) if d.sensor is not None else cast(SensorModel, self.sensor)  # set unless mixed
            sensor = sensor_at_rate(own, d.rotation_hz)
            drive = plan_drive(self.world, d, config, i, sensor)
            drive.caster = (
                self._static
                if d.road is None
                else RayCaster(drive.world.vertices, drive.world.faces, drive.world.materials)
            )
            self.drives.append(drive)
        log.info("%d drives (town: %s triangles)", len(self.drives), self.world.n_triangles if self.world else "none")

    @property
    def sensors(self) -> list[str]:
        """The sensor of every drive, in order."""
        return [d.sensor.name for d in self.drives]

    @property
    def n_frames(self) -> int:
        return sum(d.config.n_frames for d in self.drives)

    def _sweep_inputs(self, drive_index: int, frame: int):
        """(pose_at, scan time, the frame's lidar random stream, mount) of one scan."""
        drive = self.drives[drive_index]
        traj = drive.trajectory

        def pose_at(times):
            st = traj.sample(times)
            if "z" in st:
                return st["x"], st["y"], st["yaw"], st["z"], st["pitch"]
            return st["x"], st["y"], st["yaw"]

        rng = _rng(self.config.seed, _LIDAR, drive_index, frame)
        mount = drive.mount if (drive.mount.tilted or drive.mount.height_m is not None) else None
        return pose_at, float(drive.frame_times[frame]), rng, mount

    def rays(self, drive_index: int, frame: int) -> SweepRays:
        """The rays :meth:`render` casts for this scan (for timing the bare ray cast)."""
        drive = self.drives[drive_index]
        pose_at, t_end, rng, mount = self._sweep_inputs(drive_index, frame)
        return sweep_rays(drive.sensor, drive.lidar, pose_at, t_end, rng, mount)

    def render(self, drive_index: int, frame: int, *, cast_mask=None) -> SimFrame:
        """Simulate scan ``frame`` of drive ``drive_index``.

        ``cast_mask`` (e.g. :class:`lidarodom.sim.image_rays.ImageRays`): cast only the rays it
        picks; the scan then holds only their returns (see :func:`lidarodom.sim.lidar.sweep`).
        """
        drive = self.drives[drive_index]
        pose_at, t_end, rng, mount = self._sweep_inputs(drive_index, frame)
        period = 1.0 / drive.sensor.rotation_hz
        dynamic = drive.traffic.caster_at(t_end - period / 2, drive.T_world_lidar[frame, :2, 3])
        casters = [cast(RayCaster, drive.caster), dynamic]  # set by Simulation for every drive
        sw = sweep(drive.sensor, drive.lidar, pose_at, casters, t_end, rng, mount=mount, cast_mask=cast_mask)
        traj = drive.trajectory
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
