"""A driving simulator: a procedural town, a vehicle, a spinning LiDAR, reference instruments.

Public API::

    from lidarodom.sim import make_preset, Simulation, iter_frames, write_kitti_dataset

    config = make_preset("demo", seed=1)          # or SimConfig(...)
    for frame in iter_frames(config):             # streaming, no files
        frame.points, frame.T_world_lidar, frame.area, frame.role
    write_kitti_dataset(Simulation(config), "out")  # KITTI Odometry layout

See ``docs/simulator.md``.
"""

from lidarodom.sim.instruments import InstrumentConfig, InstrumentStreams
from lidarodom.sim.lidar import LidarConfig, LidarSweep, SensorMount
from lidarodom.sim.presets import PRESETS, make_preset
from lidarodom.sim.roads import RoadConfig
from lidarodom.sim.simulate import (
    Drive,
    DriveConfig,
    SimConfig,
    SimFrame,
    Simulation,
    iter_frames,
)
from lidarodom.sim.streets import AreaConfig, TownConfig
from lidarodom.sim.traffic import TrafficConfig
from lidarodom.sim.vehicle import DriveStyle
from lidarodom.sim.writer import write_kitti_dataset

__all__ = [
    "PRESETS",
    "AreaConfig",
    "Drive",
    "DriveConfig",
    "DriveStyle",
    "InstrumentConfig",
    "InstrumentStreams",
    "LidarConfig",
    "LidarSweep",
    "RoadConfig",
    "SensorMount",
    "SimConfig",
    "SimFrame",
    "Simulation",
    "TownConfig",
    "TrafficConfig",
    "iter_frames",
    "make_preset",
    "write_kitti_dataset",
]
