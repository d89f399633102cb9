"""Named simulation sizes: ``tiny`` (tests), ``demo`` (the 10-minute demo), ``paper`` (the paper's protocol).

- ``tiny``: a small town; a 60-frame training drive in A and a 40-frame test
  drive in B (about 100 frames, a few seconds).
- ``demo``: a 3,600-frame (6 min) curve-rich training drive in A and a
  1,600-frame (about 1 km) test drive, first in A then in B.  The test drive
  is long enough that its figures do not hang on one stop or one street:
  at 800 frames, seed 0 stood still 42 % of the time.
- ``paper``: the paper's protocol: a 1 h (36,000 frames, about 25 km)
  training drive in A and a 4,756-frame test drive on a different route,
  first in A, then in the never-seen area B.
- ``wide``: a training distribution for generalisation (issue 11): twelve drives
  of 40-60 s over the town and six kinds of road (highway to 130 km/h with lane
  changes and guard rails, rural roads with grades and up to 6 m/s^2 in bends,
  open fields, a car park of tight U-turns, a suburb), each with its own sensor
  from the table, mount (1.4-2.2 m, pitch and roll +-3 deg), range noise, dropouts,
  dead lasers and blocked sectors; jerk-limited speed profiles.  Eight drives train,
  two validate (role ``val``), and two test in scenes (a tree-lined avenue, the
  town's area B) and with a sensor (Ouster OS1-128) that no training drive has.
- ``scenes``: the town's sensor and level mount at town speeds (10-60 km/h) on
  the kinds of road a town has none of: a suburb, a road through open fields, a
  rural road with grades, a car park.  Four training drives, 3,400 frames.  More
  kinds of scene at the speeds the model covers, not faster roads (the tree-lined
  avenue is left out: it is one of ``wide``'s test scenes).
- ``envelope``: the whole speed envelope at every scan rate (issue 28): 27 drives
  over highways (from standing, and cruising at 90-150 km/h, with lane changes),
  rural roads and fields (60-110), an avenue (50-90), a suburb (30-50) and the town's
  areas A and B (the demo's styles, with stops), each at 5, 10 or 20 Hz (every kind of
  scene at every rate; the order is seeded); the VLP-16 on a mount and with faults drawn
  as in ``wide``.  21 drives train, 6 validate (fast and slow, every rate); no test
  drives (a benchmark takes them from other seeds).  See :mod:`lidarodom.sim.envelope`.
"""

from __future__ import annotations

import numpy as np

from lidarodom.sensors import get_sensor
from lidarodom.sim.lidar import LidarConfig, SensorMount
from lidarodom.sim.roads import RoadConfig
from lidarodom.sim.simulate import DriveConfig, SimConfig
from lidarodom.sim.streets import AreaConfig, TownConfig
from lidarodom.sim.traffic import TrafficConfig
from lidarodom.sim.vehicle import DriveStyle

__all__ = ["PRESETS", "make_preset"]

PRESETS = ("tiny", "demo", "paper", "wide", "scenes", "envelope")

# Training drives favour turns: the learned model fails where it has few
# training pairs above 20 deg/s, and corners are where those come from.
_CURVY = DriveStyle(
    turn_weight=4.0,
    stop_probability=0.15,
    street_speed_kmh=(38.0, 50.0),
    stop_dwell_s=(2.0, 8.0),
    traffic_dwell_s=(2.0, 6.0),
)
_TEST = DriveStyle(turn_weight=2.0)


def _tiny_town() -> TownConfig:
    return TownConfig(
        area_a=AreaConfig(n_x=3, n_y=3, spacing_m=(70.0, 90.0), n_roundabouts=1, n_open_cells=1),
        area_b=AreaConfig(
            n_x=3,
            n_y=3,
            spacing_m=(90.0, 120.0),
            jitter_m=8.0,
            one_way=False,
            half_width_m=6.5,
            n_roundabouts=1,
            n_open_cells=1,
            style="suburban",
        ),
        link_length_m=60.0,
    )


# The wide preset: sensors of the training and validation drives, and the one held out for testing.
WIDE_TRAIN_SENSORS = ("vlp16", "puck-hires", "vlp32c", "hdl32e", "hdl64e", "os1-64")
WIDE_TEST_SENSOR = "os1-128"
_SPORTY = 6.5  # m/s^2: the style's limit; each corner draws 75-100 % of it, so peaks reach about 6
_WIDE_DRIVES = (
    # sequence, role, frames, scene (town area or road kind), style, max grade
    ("00", "train", 500, "A", "sporty", 0.0),
    ("01", "train", 450, "A", "calm", 0.0),
    ("02", "train", 600, "highway", "highway", 0.04),
    ("03", "train", 500, "rural", "sporty_road", 0.07),
    ("04", "train", 400, "fields", "road", 0.02),
    ("05", "train", 400, "carpark", "carpark", 0.0),
    ("06", "train", 450, "suburb", "suburb", 0.05),
    ("07", "train", 400, "rural", "road", 0.05),
    ("08", "val", 400, "A", "sporty", 0.0),
    ("09", "val", 400, "highway", "highway", 0.03),
    ("10", "test", 600, "avenue", "road", 0.05),
    ("11", "test", 600, "B", "calm", 0.0),
)


def _wide_style(kind: str) -> DriveStyle:
    jerk = {"jerk_window_s": 1.5}
    if kind == "sporty":  # town corners at up to ~6 m/s^2, turns weighted up
        return _CURVY.model_copy(
            update={"max_lateral_accel": _SPORTY, "max_yaw_rate_degs": 50.0, "max_accel": 2.8, "max_brake": 3.5, **jerk}
        )
    if kind == "calm":  # stops at lines, tight corners at walking pace
        return DriveStyle(turn_weight=3.0, stop_probability=0.35, max_lateral_accel=2.0, max_yaw_rate_degs=25.0, **jerk)
    common = {"traffic_stops_per_km": 0.0, "start_dwell_s": 2.0, **jerk}
    if kind == "highway":  # from standing on the shoulder up to 130 km/h
        return DriveStyle(street_speed_kmh=(105.0, 132.0), max_accel=2.6, max_brake=3.0, stop_probability=0.0, **common)
    if kind == "sporty_road":
        return DriveStyle(
            street_speed_kmh=(70.0, 100.0),
            max_lateral_accel=_SPORTY,
            max_yaw_rate_degs=40.0,
            max_accel=2.8,
            max_brake=3.5,
            stop_probability=0.0,
            **common,
        )
    if kind == "road":
        return DriveStyle(street_speed_kmh=(55.0, 95.0), max_lateral_accel=3.0, stop_probability=0.0, **common)
    if kind == "suburb":
        return DriveStyle(street_speed_kmh=(30.0, 50.0), stop_probability=0.3, stop_dwell_s=(1.5, 6.0), **common)
    if kind == "carpark":  # aisles at 10-20 km/h, U-turns of 8 m radius, a stop now and then
        return DriveStyle(
            street_speed_kmh=(10.0, 20.0),
            max_lateral_accel=1.5,
            max_accel=1.5,
            max_brake=2.0,
            stop_probability=0.3,
            stop_dwell_s=(1.5, 5.0),
            **common,
        )
    raise ValueError(kind)


def _wide_sensor_setup(seed: int, index: int, sensor: str, purpose: int = 1001) -> tuple[SensorMount, LidarConfig]:
    """A drive's mount and sensor faults, drawn from (seed, purpose, drive) and (seed, purpose + 1, drive)."""
    model = get_sensor(sensor)
    mount_rng = np.random.default_rng([seed, purpose, index])
    mount = SensorMount(
        height_m=round(float(mount_rng.uniform(1.4, 2.2)), 3),
        pitch_deg=round(float(mount_rng.uniform(-3.0, 3.0)), 3),
        roll_deg=round(float(mount_rng.uniform(-3.0, 3.0)), 3),
    )
    rng = np.random.default_rng([seed, purpose + 1, index])
    noise = round(float(model.range_noise_std_m * rng.uniform(0.7, 2.0)), 4)
    dropout = round(float(rng.uniform(0.005, 0.03)), 4)
    dead = sorted(int(b) for b in rng.choice(model.n_beams, size=int(rng.integers(1, 3)), replace=False))
    dead = dead if rng.random() < 0.35 else []
    sectors = [
        (round(float(rng.uniform(0.0, 360.0)), 2), round(float(rng.uniform(4.0, 25.0)), 2))
        for _ in range(int(rng.integers(1, 3)))
    ]
    sectors = sectors if rng.random() < 0.3 else []
    lidar = LidarConfig(
        range_noise_std_m=noise, dropout_probability=dropout, dead_lasers=dead, blocked_sectors_deg=sectors
    )
    return mount, lidar


def _wide(seed: int, sensor: str | None) -> SimConfig:
    drives = []
    # The training drives take the training sensors in a seeded order (every one of them
    # trains at least once); the validation drives draw theirs; the test drives get the held-out one.
    order = np.random.default_rng([seed, 1000]).permutation(len(WIDE_TRAIN_SENSORS))
    n_train = 0
    for i, (seq, role, n_frames, scene, style, grade) in enumerate(_WIDE_DRIVES):
        if sensor is not None:
            name = sensor
        elif role == "test":
            name = WIDE_TEST_SENSOR
        elif role == "train":
            name = WIDE_TRAIN_SENSORS[order[n_train % len(order)]]
            n_train += 1
        else:
            name = WIDE_TRAIN_SENSORS[int(np.random.default_rng([seed, 1000, i]).integers(len(WIDE_TRAIN_SENSORS)))]
        mount, lidar = _wide_sensor_setup(seed, i, name)
        road = None
        if scene not in ("A", "B"):
            road = RoadConfig(kind=scene, max_grade=grade, parked_share=0.75 if scene == "carpark" else 0.3)
        drives.append(
            DriveConfig(
                sequence=seq,
                role=role,
                n_frames=n_frames,
                areas=scene if scene in ("A", "B") else "A",
                skip_s=0.0 if scene == "highway" else 5.0,
                style=_wide_style(style),
                road=road,
                sensor=name,
                mount=mount,
                lidar=lidar,
            )
        )
    return SimConfig(seed=seed, preset="wide", sensor=sensor or "mixed", drives=drives)


# sequence, frames, road kind, speed range km/h, max grade
_SCENE_DRIVES = (
    ("00", 1100, "suburb", (25.0, 50.0), 0.04),
    ("01", 800, "fields", (35.0, 60.0), 0.02),
    ("02", 800, "rural", (35.0, 60.0), 0.05),
    ("03", 700, "carpark", (10.0, 20.0), 0.0),
)


def _scenes(seed: int, sensor: str | None) -> SimConfig:
    drives = []
    for seq, n_frames, kind, speed, grade in _SCENE_DRIVES:
        base = _wide_style("carpark" if kind == "carpark" else "suburb")
        style = base.model_copy(update={"street_speed_kmh": speed})
        road = RoadConfig(kind=kind, max_grade=grade, parked_share=0.75 if kind == "carpark" else 0.3)
        drives.append(DriveConfig(sequence=seq, role="train", n_frames=n_frames, skip_s=5.0, style=style, road=road))
    return SimConfig(seed=seed, preset="scenes", sensor=sensor or "vlp16", drives=drives)


def make_preset(name: str, *, seed: int = 0, sensor: str | None = None) -> SimConfig:
    """The :class:`SimConfig` of a named preset.

    ``sensor``: the sensor of every drive (default: the VLP-16; in ``wide`` a sensor
    drawn per drive, and the Ouster OS1-128 for the test drives).  ``envelope`` turns
    the sensor of each drive at its own rate (5, 10 or 20 Hz).
    """
    if name == "wide":
        return _wide(seed, sensor)
    if name == "scenes":
        return _scenes(seed, sensor)
    if name == "envelope":  # its own module (it reuses this one's styles)
        from lidarodom.sim.envelope import envelope

        return envelope(seed, sensor)
    sensor = sensor or "vlp16"
    if name == "tiny":
        return SimConfig(
            seed=seed,
            preset=name,
            sensor=sensor,
            town=_tiny_town(),
            traffic=TrafficConfig(cars_area_a=6, cars_area_b=4, pedestrians_area_a=15, pedestrians_area_b=5),
            # The tiny training drive never stops, so the 6 s it records are sure to move and turn.
            drives=[
                DriveConfig(
                    sequence="00",
                    role="train",
                    n_frames=60,
                    areas="A",
                    skip_s=20.0,
                    style=_CURVY.model_copy(update={"stop_probability": 0.0, "traffic_stops_per_km": 0.0}),
                ),
                DriveConfig(sequence="01", role="test", n_frames=40, areas="B", style=_TEST, skip_s=20.0),
            ],
        )
    if name == "demo":
        return SimConfig(
            seed=seed,
            preset=name,
            sensor=sensor,
            drives=[
                DriveConfig(sequence="00", role="train", n_frames=3600, areas="A", style=_CURVY),
                DriveConfig(sequence="01", role="test", n_frames=1600, areas="AB", fraction_in_a=0.5, style=_TEST),
            ],
        )
    if name == "paper":
        return SimConfig(
            seed=seed,
            preset=name,
            sensor=sensor,
            drives=[
                DriveConfig(sequence="00", role="train", n_frames=36000, areas="A", style=_CURVY),
                DriveConfig(sequence="01", role="test", n_frames=4756, areas="AB", fraction_in_a=0.55, style=_TEST),
            ],
        )
    raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
