"""Spinning-LiDAR sensor models shared by the image builder and the simulator.

Each model is plain data: beam elevations, azimuth resolution at the nominal
rotation rate, range limits and range noise, taken from the manufacturers'
data sheets (and, for the HDL-64E, from the KITTI car's calibration).  All
angles are in degrees because data sheets quote them that way; everything
else is SI.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from lidarodom.errors import LidarodomError

__all__ = [
    "SENSORS",
    "HDL32E",
    "HDL64E",
    "OS1_64",
    "OS1_128",
    "PUCK_HIRES",
    "VLP16",
    "VLP32C",
    "SensorMismatchError",
    "SensorModel",
    "VelodynePackets",
    "get_sensor",
    "list_sensors",
    "sensor_of_model",
    "packet_sensors",
    "sensor_rule",
]


class VelodynePackets(BaseModel):
    """How a Velodyne sensor's 1206-byte data packets identify and time it (user manuals, section 9)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    factory_bytes: tuple[int, ...] = Field(description="values of the packet's byte 1205 (the model)")
    firing_us: float = Field(gt=0, description="duration of one firing sequence")
    firings_per_packet: int = Field(gt=0)
    decoder_model: str = Field(description="the velodyne_decoder.Model member that decodes it")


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
    packets: VelodynePackets | None = Field(None, description="its live packet format, if lidarodom decodes it")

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
    packets=VelodynePackets(factory_bytes=(0x22,), firing_us=55.296, firings_per_packet=24, decoder_model="VLP16"),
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
    packets=VelodynePackets(factory_bytes=(0x21,), firing_us=46.080, firings_per_packet=12, decoder_model="HDL32E"),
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

# VLP-32C user manual, table 9-2: 32 lasers from -25 to +15 deg, dense around the horizon;
# 0.2 deg at 10 Hz, 200 m, +-3 cm.  Listed in firing order.
VLP32C = SensorModel(
    name="vlp32c",
    beam_elevations_deg=(
        -25.0,
        -1.0,
        -1.667,
        -15.639,
        -11.31,
        0.0,
        -0.667,
        -8.843,
        -7.254,
        0.333,
        -0.333,
        -6.148,
        -5.333,
        1.333,
        0.667,
        -4.0,
        -4.667,
        1.667,
        1.0,
        -3.667,
        -3.333,
        3.333,
        2.333,
        -2.667,
        -3.0,
        7.0,
        4.667,
        -2.333,
        -2.0,
        15.0,
        10.333,
        -1.333,
    ),
    azimuth_resolution_deg=0.2,
    rotation_hz=10.0,
    min_range_m=1.0,
    max_range_m=200.0,
    range_noise_std_m=0.03,
    mount_height_m=1.8,
    range_resolution_m=0.004,
    packets=VelodynePackets(factory_bytes=(0x28,), firing_us=55.296, firings_per_packet=12, decoder_model="VLP32C"),
)

# Puck Hi-Res user manual: the VLP-16's packets with 16 lasers from -10 to +10 deg (1.33 deg apart).
PUCK_HIRES = SensorModel(
    name="puck-hires",
    beam_elevations_deg=(
        -10.0,
        0.67,
        -8.67,
        2.0,
        -7.33,
        3.33,
        -6.0,
        4.67,
        -4.67,
        6.0,
        -3.33,
        7.33,
        -2.0,
        8.67,
        -0.67,
        10.0,
    ),
    azimuth_resolution_deg=0.2,
    rotation_hz=10.0,
    min_range_m=0.5,
    max_range_m=100.0,
    range_noise_std_m=0.03,
    mount_height_m=1.8,
    range_resolution_m=0.002,
    packets=VelodynePackets(factory_bytes=(0x24,), firing_us=55.296, firings_per_packet=24, decoder_model="PuckHiRes"),
)


def _ouster_os1(n_beams: int) -> SensorModel:
    """Ouster OS1 (gen 2) data sheet: 45 deg vertical FOV (+22.5..-22.5, uniform), 1024 columns at 10 Hz
    (2048 is the other mode), 120 m, +-3 cm typical precision, ranges in mm.  Not decoded live.

    Its beams are listed top to bottom (Ouster's channel order); the simulator fires every
    column's beams at once (the real sensor staggers them by a few degrees in azimuth).
    """
    return SensorModel(
        name=f"os1-{n_beams}",
        beam_elevations_deg=tuple(float(e) for e in np.round(np.linspace(22.5, -22.5, n_beams), 4)),
        azimuth_resolution_deg=360.0 / 1024,
        rotation_hz=10.0,
        min_range_m=0.3,
        max_range_m=120.0,
        range_noise_std_m=0.03,
        mount_height_m=1.8,
        range_resolution_m=0.001,
    )


OS1_64 = _ouster_os1(64)
OS1_128 = _ouster_os1(128)

# The one sensor table: the simulator, the image checks and live packet decoding read it.
SENSORS: dict[str, SensorModel] = {s.name: s for s in (VLP16, PUCK_HIRES, VLP32C, HDL32E, HDL64E, OS1_64, OS1_128)}
_ALIASES = {
    "hdl64": "hdl64e",
    "kitti": "hdl64e",
    "hdl32": "hdl32e",
    "vlp-16": "vlp16",
    "vlp-32c": "vlp32c",
    "puck-lite": "vlp16",
    "os1-64-1024": "os1-64",
    "os1-128-1024": "os1-128",
}


def list_sensors() -> list[str]:
    return sorted(SENSORS)


def packet_sensors() -> dict[str, SensorModel]:
    """The sensors whose live Velodyne packets lidarodom decodes, by name."""
    return {name: s for name, s in SENSORS.items() if s.packets is not None}


def get_sensor(name: str) -> SensorModel:
    """Look a sensor up by name (``vlp16``, ``hdl32e``, ``hdl64e``, ``os1-64``; ``hdl64``/``kitti`` too)."""
    key = _ALIASES.get(name.lower(), name.lower())
    try:
        return SENSORS[key]
    except KeyError:
        raise ValueError(f"unknown sensor {name!r}; known: {', '.join(list_sensors())}") from None


def sensor_of_model(model: str | None) -> str:
    """The table name of a Velodyne model as the decoder or a user spells it (``VLP16``, ``HDL64E_S2``).

    '' when unknown.
    """
    if not model:
        return ""
    key = str(model).lower().replace("_", "-")
    for name, sensor in SENSORS.items():
        decoder = sensor.packets.decoder_model.lower() if sensor.packets else ""
        if key in (name, decoder) or key.replace("-", "") in (name.replace("-", ""), decoder):
            return name
    if key.startswith("hdl-64") or key.startswith("hdl64"):
        return "hdl64e"
    return _ALIASES.get(key, "")


class SensorMismatchError(LidarodomError, ValueError):
    """A model trained on one sensor meets the scans of another (see :func:`sensor_rule`)."""


def sensor_rule(trained: Iterable[str], data: Iterable[str], *, where: str, any_sensor: bool = False) -> list[str]:
    """The one rule every command applies to a model's sensors and the data's: the warnings to record.

    A model trained on a single sensor, given the scans of another named sensor, is refused
    (SensorMismatchError) unless ``any_sensor``: another beam layout, so its estimates are not
    comparable, and a report or a CSV of them looks like any other.  A model trained on several
    sensors (a sensor-randomised store, or the bundled model) is meant for sensors it never saw:
    there the mismatch is a warning.  Unnamed sensors on either side: nothing to compare.  The
    data-based half of the rule, the elevation-band check (every row of the image must get
    returns), is applied by the same commands wherever scans are read.
    """
    trained_set, data_set = set(trained) - {""}, set(data) - {""}
    if not trained_set or not data_set or data_set <= trained_set:
        return []
    unseen = ", ".join(sorted(data_set - trained_set))
    if len(trained_set) > 1:
        return [
            f"the model was trained on {len(trained_set)} sensors ({', '.join(sorted(trained_set))}), "
            f"not on {unseen} ({where}): a sensor it never saw"
        ]
    msg = (
        f"the model was trained on {', '.join(sorted(trained_set))} scans, the data ({where}) holds "
        f"{', '.join(sorted(data_set))}: another beam layout, so its estimates are not comparable"
    )
    if not any_sensor:
        raise SensorMismatchError(f"{msg}; use data of the model's sensor, or pass --any-sensor to do it anyway")
    return [msg]
