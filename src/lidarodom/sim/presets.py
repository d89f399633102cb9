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
"""

from __future__ import annotations

from lidarodom.sim.network import AreaConfig, TownConfig
from lidarodom.sim.simulate import DriveConfig, SimConfig
from lidarodom.sim.traffic import TrafficConfig
from lidarodom.sim.vehicle import DriveStyle

__all__ = ["PRESETS", "make_preset"]

PRESETS = ("tiny", "demo", "paper")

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


def make_preset(name: str, *, seed: int = 0, sensor: str = "vlp16") -> SimConfig:
    """The :class:`SimConfig` of a named preset."""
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
