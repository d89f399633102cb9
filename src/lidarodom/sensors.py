"""Spinning-LiDAR sensor models shared by the image builder and the simulator.

Each model is plain data: beam elevations, azimuth resolution at the nominal
rotation rate, range limits and range noise, taken from the manufacturers'
data sheets (and, for the HDL-64E, from the KITTI car's calibration).  All
angles are in degrees because data sheets quote them that way; everything
else is SI.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["SensorModel", "SENSORS", "get_sensor", "list_sensors", "VLP16", "HDL32E", "HDL64E"]


class SensorModel(BaseModel):
    """A rotating multi-beam LiDAR, as data."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    beam_elevations_deg: tuple[float, ...] = Field(description="one per laser, in firing order")
    azimuth_resolution_deg: float = Field(gt=0, description="horizontal step at rotation_hz")
    rotation_hz: float = Field(gt=0)
    min_range_m: float = Field(ge=0)
    max_range_m: float = Field(gt=0)
    range_noise_std_m: float = Field(ge=0, description="1-sigma range noise")
    mount_height_m: float = Field(description="typical height of the sensor above the road")
    range_resolution_m: float = Field(gt=0, description="distance quantum of the packet format")

    @field_validator("beam_elevations_deg")
    @classmethod
    def _beams_in_range(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v:
            raise ValueError("a sensor needs at least one beam")
        if any(not -90.0 < e < 90.0 for e in v):
            raise ValueError("beam elevations must lie strictly between -90 and +90 degrees")
        return v

    @property
    def n_beams(self) -> int:
        return len(self.beam_elevations_deg)

    @property
    def sweep_period_s(self) -> float:
        return 1.0 / self.rotation_hz

    @property
    def points_per_revolution(self) -> int:
        """Returns per full revolution if every ray hits something."""
        return self.n_beams * int(round(360.0 / self.azimuth_resolution_deg))

    def elevations_rad(self) -> np.ndarray:
        return np.radians(np.asarray(self.beam_elevations_deg, dtype=np.float64))


# VLP-16 user manual: 16 lasers, -15..+15 deg every 2 deg (firing order
# interleaves them), 0.2 deg at 10 Hz, 100 m, +-3 cm typical accuracy,
# distances in 2 mm units.  Roof-mounted at about 1.8 m as in the paper.
VLP16 = SensorModel(
    name="vlp16",
    beam_elevations_deg=(-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15),
    azimuth_resolution_deg=0.2,
    rotation_hz=10.0,
    min_range_m=0.5,
    max_range_m=100.0,
    range_noise_std_m=0.03,
    mount_height_m=1.8,
    range_resolution_m=0.002,
)

# HDL-32E manual: 32 lasers from -30.67 to +10.67 deg (1.33 deg apart),
# about 0.16 deg at 10 Hz, 80-100 m, +-2 cm, 2 mm units.
HDL32E = SensorModel(
    name="hdl32e",
    beam_elevations_deg=tuple(float(e) for e in np.round(np.linspace(-30.67, 10.67, 32), 3)),
    azimuth_resolution_deg=0.16,
    rotation_hz=10.0,
    min_range_m=1.0,
    max_range_m=100.0,
    range_noise_std_m=0.02,
    mount_height_m=1.8,
    range_resolution_m=0.002,
)

# HDL-64E (S2, as on the KITTI car at 1.73 m): upper block of 32 lasers from
# +2.0 to -8.33 deg in 1/3 deg steps, lower block of 32 from -8.83 to
# -24.33 deg in 1/2 deg steps; 120 m, +-2 cm.  The data sheet's 0.09 deg is
# at 5 Hz: at 10 Hz the ~1.33 M points/s give ~2,083 firings per revolution,
# 0.1728 deg, ~133k rays (KITTI scans hold 120-127k points).
HDL64E = SensorModel(
    name="hdl64e",
    beam_elevations_deg=tuple(
        float(e) for e in np.round(np.concatenate([2.0 - np.arange(32) / 3.0, -8.83 - 0.5 * np.arange(32)]), 3)
    ),
    azimuth_resolution_deg=0.1728,
    rotation_hz=10.0,
    min_range_m=0.9,
    max_range_m=120.0,
    range_noise_std_m=0.02,
    mount_height_m=1.73,
    range_resolution_m=0.002,
)

SENSORS: dict[str, SensorModel] = {"vlp16": VLP16, "hdl32e": HDL32E, "hdl64e": HDL64E}
_ALIASES = {"hdl64": "hdl64e", "kitti": "hdl64e", "hdl32": "hdl32e", "vlp-16": "vlp16"}


def list_sensors() -> list[str]:
    return sorted(SENSORS)


def get_sensor(name: str) -> SensorModel:
    """Look a sensor up by name (``vlp16``, ``hdl32e``, ``hdl64e``; ``hdl64``/``kitti`` too)."""
    key = _ALIASES.get(name.lower(), name.lower())
    try:
        return SENSORS[key]
    except KeyError:
        raise ValueError(f"unknown sensor {name!r}; known: {', '.join(list_sensors())}") from None
