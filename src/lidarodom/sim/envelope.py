"""The ``envelope`` preset: the whole speed envelope, 0-150 km/h, at 5, 10 and 20 Hz (issue 28).

A training and validation set for a model that must read motion at any speed up to
150 km/h from scans taken at any common rate: highways (from standing to 150 km/h, and
at cruise, with lane changes), rural roads and roads through fields at 60-110 km/h, a
tree-lined avenue at 50-90, a suburb at 30-50 with stops at crossings, and the town's
areas A and B in the demo preset's styles (stops at lines and behind traffic).

The drives come in groups of three that take the three scan rates in a seeded order
(the draw only permutes), so every kind of scene is driven at every rate, the fast
ones and the slow ones alike.  A drive has the same number of frames whatever its
rate, so each rate gets a third of the pairs (a 5 Hz drive lasts four times as long
as a 20 Hz one).  The sensor (the VLP-16 unless ``sensor`` names another) sits on a
mount and has faults drawn per drive as in ``wide``.  Roles: ``train`` and ``val``
(16 % of the frames: two groups, one fast, one slow); no ``test`` drives, which a
benchmark takes from other seeds.  Every draw comes from (seed, purpose, drive or group).
"""

from __future__ import annotations

import numpy as np

from lidarodom.sim.presets import _CURVY, _TEST, _wide_sensor_setup, _wide_style
from lidarodom.sim.roads import RoadConfig
from lidarodom.sim.simulate import DriveConfig, SimConfig
from lidarodom.sim.vehicle import DriveStyle

__all__ = ["ENVELOPE_GROUPS", "RATES_HZ", "envelope", "envelope_rates"]

RATES_HZ = (5.0, 10.0, 20.0)
_RATE, _MOUNT = 2000, 2001  # purposes of the preset's random streams (2001, 2002: mount, faults)

# role, then three drives of (scene: town area or road kind, style, frames, skip_s, max grade).
_HIGHWAYS = (("highway", "standing", 800, 0.0, 0.04), ("highway", "cruise", 800, 25.0, 0.03))
ENVELOPE_GROUPS = (
    ("train", (*_HIGHWAYS, ("highway", "brisk", 700, 20.0, 0.04))),
    ("train", (("rural", "rural", 550, 15.0, 0.06),) * 3),
    ("train", (("fields", "fields", 500, 15.0, 0.02),) * 3),
    ("train", (("avenue", "avenue", 500, 15.0, 0.05),) * 3),
    ("train", (("suburb", "suburb", 450, 5.0, 0.05),) * 3),
    ("train", (("A", "town_a", 500, 0.0, 0.0),) * 3),
    ("train", (("B", "town_b", 450, 0.0, 0.0),) * 3),
    (
        "val",
        (
            ("highway", "cruise", 350, 25.0, 0.03),
            ("highway", "standing", 350, 0.0, 0.03),
            ("rural", "rural", 350, 15.0, 0.05),
        ),
    ),
    ("val", (("A", "town_a", 350, 0.0, 0.0), ("suburb", "suburb", 350, 5.0, 0.04), ("B", "town_b", 350, 0.0, 0.0))),
)

# km/h targets per stretch (500-1,200 m zones on the highway); bends and lane changes slow the car below them.
_SPEEDS = {
    "standing": (120.0, 150.0),  # from standing on the shoulder
    "cruise": (130.0, 150.0),  # recorded from 25 s on: at cruise
    "brisk": (90.0, 130.0),
    "rural": (60.0, 110.0),
    "fields": (60.0, 110.0),
    "avenue": (50.0, 90.0),
    "suburb": (30.0, 50.0),
}


def _style(name: str) -> DriveStyle:
    """The town styles of the demo preset, or ``wide``'s road styles (jerk-limited) at this preset's speeds."""
    if name == "town_a":
        return _CURVY
    if name == "town_b":
        return _TEST
    base = _wide_style(
        {"standing": "highway", "cruise": "highway", "brisk": "highway", "suburb": "suburb"}.get(name, "road")
    )
    return DriveStyle.model_validate({**base.model_dump(), "street_speed_kmh": _SPEEDS[name]})


def envelope_rates(seed: int) -> list[float]:
    """The scan rate of every drive, in order: each group of three takes the three rates in a seeded order."""
    rates = []
    for g, (_, drives) in enumerate(ENVELOPE_GROUPS):
        order = np.random.default_rng([seed, _RATE, g]).permutation(len(RATES_HZ))
        rates += [RATES_HZ[k] for k in order[: len(drives)]]
    return rates


def envelope(seed: int, sensor: str | None) -> SimConfig:
    """The ``envelope`` preset's configuration (``sensor``: every drive's; default the VLP-16)."""
    name = sensor or "vlp16"
    rows = [(role, *drive) for role, drives in ENVELOPE_GROUPS for drive in drives]
    drives = []
    for i, ((role, scene, style, n_frames, skip, grade), rate) in enumerate(zip(rows, envelope_rates(seed))):
        mount, lidar = _wide_sensor_setup(seed, i, name, purpose=_MOUNT)
        town = scene in ("A", "B")
        road = None if town else RoadConfig(kind=scene, max_grade=grade, parked_share=0.3)
        drives.append(
            DriveConfig(
                sequence=f"{i:02d}",
                role=role,
                n_frames=n_frames,
                areas=scene if town else "A",
                skip_s=skip,
                style=_style(style),
                road=road,
                mount=mount,
                lidar=lidar,
                rotation_hz=rate,
            )
        )
    return SimConfig(seed=seed, preset="envelope", sensor=name, drives=drives)
