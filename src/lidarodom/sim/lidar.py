"""A spinning multi-beam LiDAR sweeping the town from a moving vehicle.

One revolution takes 1/rotation_hz seconds (a drive may turn the sensor at another
rate than its own: :func:`sensor_at_rate`, whose azimuth step scales with the rate) and
is cut at a fixed azimuth (behind the car, where the data image does not look).  It starts at a random
fraction of an azimuth step (a new one each revolution, any real number), so
that rays do not sit on image column edges.
The head turns clockwise seen from above, as Velodyne sensors do.  With motion
distortion on, every column is fired from the pose of the vehicle at its own
firing time and the point is expressed in the sensor frame of that instant,
as a real driver delivers raw points; with it off, the whole scan is fired
from the pose at the scan time (the end of the sweep).

The sensor may be mounted tilted (:class:`SensorMount`: height, pitch and roll
on the vehicle) and the vehicle may pitch on a grade; rays are then cast from the
full 3D pose of the sensor at each firing time and the points are still given in
the sensor's own (tilted) frame, as a real driver delivers them.

Returns are lost beyond range, into the sky, more often at grazing incidence
and on dark surfaces (a detection probability that falls with
albedo x cos(incidence) / range^2), and at random (dropouts).  Ranges get
Gaussian noise and are quantised like the packet format.  Reflectivity is a
byte as in Velodyne packets (0-100 diffuse, 101-255 retro-reflective);
intensity = byte / 255.  Faults of a particular unit or installation: dead
lasers (no returns at all) and blocked azimuth sectors (a roof rack, another
sensor) in the sensor frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sensors import SensorModel
from lidarodom.sim.meshes import MATERIAL_ALBEDO, MATERIAL_RETRO
from lidarodom.sim.raycast import Hits, RayCaster, cast_nearest

__all__ = [
    "LidarConfig",
    "LidarSweep",
    "SensorMount",
    "SweepRays",
    "laser_azimuth_offsets",
    "laser_vertical_offsets",
    "mount_rotation",
    "n_columns",
    "sensor_at_rate",
    "sweep",
    "sweep_rays",
]

# VLP-16 manual: one laser fires every 2.304 us, a firing sequence every 55.296 us.
VLP16_LASER_DT_S = 2.304e-6
VLP16_SEQUENCE_DT_S = 55.296e-6
# VLP-16 manual, vertical correction per laser (firing order): the lasers sit
# a few millimetres above or below the optical centre.
VLP16_VERTICAL_OFFSETS_M = (
    np.array([11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7, -11.2]) * 1e-3
)


class LidarConfig(BaseModel):
    """How the simulated sensor behaves (beyond its data sheet, :class:`SensorModel`)."""

    model_config = ConfigDict(extra="forbid")

    motion_distortion: bool = True
    random_phase: bool = True
    cut_azimuth_deg: float = Field(180.0, description="where a revolution starts and ends (180 = behind)")
    dropout_probability: float = Field(0.01, ge=0, le=1)
    detection_range_m: float = Field(
        100.0, gt=0, description="range at which a 10% target at normal incidence returns with p=0.63"
    )
    range_noise_std_m: float | None = Field(None, ge=0, description="None: the sensor's data-sheet value")
    reflectivity_noise: float = Field(2.0, ge=0, description="1-sigma, in reflectivity units")
    dead_lasers: list[int] = Field(
        default_factory=list, description="indices (firing order, as in the sensor table) of lasers that never return"
    )
    blocked_sectors_deg: list[tuple[float, float]] = Field(
        default_factory=list,
        description="(start, width) of sensor-frame azimuth sectors [deg, counter-clockwise from x] with no returns",
    )


class SensorMount(BaseModel):
    """Where the sensor sits on the vehicle: height above the road and tilt.

    The sensor frame is the vehicle frame (x forward, y left, z up, origin on the road
    below the sensor) raised by ``height_m`` and turned by ``Ry(pitch) @ Rx(roll)``:
    positive pitch tips the sensor's x axis down towards the road ahead (right-handed
    about y), positive roll lifts its left side (right-handed about x).
    """

    model_config = ConfigDict(extra="forbid")

    height_m: float | None = Field(None, gt=0, description="None: the sensor's typical height (sensor table)")
    pitch_deg: float = Field(0.0, ge=-10, le=10)
    roll_deg: float = Field(0.0, ge=-10, le=10)

    @property
    def tilted(self) -> bool:
        return self.pitch_deg != 0.0 or self.roll_deg != 0.0


def mount_rotation(mount: SensorMount) -> np.ndarray:
    """R_vehicle_sensor (3, 3) of a mount: Ry(pitch) @ Rx(roll)."""
    p, r = np.radians(mount.pitch_deg), np.radians(mount.roll_deg)
    ry = np.array([[np.cos(p), 0.0, np.sin(p)], [0.0, 1.0, 0.0], [-np.sin(p), 0.0, np.cos(p)]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(r), -np.sin(r)], [0.0, np.sin(r), np.cos(r)]])
    return ry @ rx


@dataclass
class LidarSweep:
    """One revolution as the sensor reports it, column by column (firing order)."""

    ranges_m: np.ndarray  # float32 (n_cols, n_beams), 0 where there is no return
    reflectivity: np.ndarray  # uint8 (n_cols, n_beams)
    azimuth_rad: np.ndarray  # float64 (n_cols, n_beams), sensor frame, counter-clockwise from x
    elevation_rad: np.ndarray  # float64 (n_beams,)
    vertical_offset_m: np.ndarray  # float64 (n_beams,), laser height above the optical centre
    column_times: np.ndarray  # float64 (n_cols,), absolute (drive) time of each firing column
    t_end: float

    @property
    def first_azimuth_deg(self) -> float:
        return float(np.degrees(self.azimuth_rad[0, 0]))

    def points(self) -> np.ndarray:
        """float32 (N, 4): x, y, z (sensor frame at firing time), intensity; returns only."""
        return _points_kernel(
            self.ranges_m,
            self.reflectivity,
            self.azimuth_rad,
            np.asarray(self.elevation_rad, np.float64),
            np.asarray(self.vertical_offset_m, np.float64),
        )

    def point_times(self) -> np.ndarray:
        """Firing time of every returned point (same order as :meth:`points`)."""
        valid = self.ranges_m > 0
        return np.broadcast_to(self.column_times[:, None], self.ranges_m.shape)[valid]


def laser_azimuth_offsets(sensor: SensorModel) -> np.ndarray:
    """Azimuth lag (rad, >= 0) of each laser behind its column: lasers fire one after another."""
    if sensor.n_beams != 16:
        return np.zeros(sensor.n_beams)  # HDL lasers fire in simultaneous groups: ignored
    step = np.radians(sensor.azimuth_resolution_deg)
    return np.arange(16) * VLP16_LASER_DT_S / VLP16_SEQUENCE_DT_S * step


def laser_vertical_offsets(sensor: SensorModel) -> np.ndarray:
    """Height (m) of each laser above the sensor origin (VLP-16 manual; 0 for others)."""
    return VLP16_VERTICAL_OFFSETS_M.copy() if sensor.n_beams == 16 else np.zeros(sensor.n_beams)


def sensor_at_rate(sensor: SensorModel, rotation_hz: float | None) -> SensorModel:
    """``sensor`` turning at ``rotation_hz`` (None or its own rate: ``sensor`` itself).

    A spinning LiDAR fires at the same rate whatever it turns at, so its azimuth step
    scales with the rotation rate: a VLP-16 is 0.1 deg at 5 Hz, 0.2 at 10 Hz, 0.4 at 20 Hz.
    """
    if rotation_hz is None or rotation_hz == sensor.rotation_hz:
        return sensor
    step = sensor.azimuth_resolution_deg * rotation_hz / sensor.rotation_hz
    return sensor.model_copy(update={"rotation_hz": float(rotation_hz), "azimuth_resolution_deg": step})


def n_columns(sensor: SensorModel) -> int:
    """Firing columns per revolution (1800 for a VLP-16 at 10 Hz)."""
    return int(round(360.0 / sensor.azimuth_resolution_deg))


def column_layout(sensor: SensorModel, cfg: LidarConfig, t_end: float, rng: np.random.Generator):
    """Column azimuths (rad, decreasing: clockwise) and firing times of one revolution."""
    n_cols = n_columns(sensor)
    step_deg = 360.0 / n_cols
    # A continuous phase: with any grid of phases (even the packets' 0.01 degree), some
    # laser of the VLP-16 (they lag by 1/120 degree each) would sit on the image's
    # column edges in some revolutions.
    phase_deg = float(rng.uniform(0.0, step_deg)) if cfg.random_phase else 0.0
    frac = (phase_deg + step_deg * np.arange(n_cols)) / 360.0
    azimuth = np.radians(cfg.cut_azimuth_deg) - 2 * np.pi * frac
    period = 1.0 / sensor.rotation_hz
    times = t_end - period + frac * period
    return azimuth, times


@dataclass
class SweepRays:
    """The rays of one revolution: (n_cols * n_beams) world-frame rays, column-major (firing order)."""

    azimuth_rad: np.ndarray  # float64 (n_cols, n_beams), sensor frame
    elevation_rad: np.ndarray  # float64 (n_beams,)
    vertical_offset_m: np.ndarray  # float64 (n_beams,)
    column_times: np.ndarray  # float64 (n_cols,)
    origins: np.ndarray  # float32 (n_rays, 3)
    directions: np.ndarray  # float32 (n_rays, 3), unit
    world_azimuth: np.ndarray  # float64 (n_rays,)


def sweep_rays(sensor, cfg: LidarConfig, pose_at, t_end: float, rng, mount: SensorMount | None = None) -> SweepRays:
    """The rays :func:`sweep` casts for the revolution ending at ``t_end`` (draws its phase from ``rng``)."""
    col_az, col_t = column_layout(sensor, cfg, t_end, rng)
    az = col_az[:, None] - laser_azimuth_offsets(sensor)[None, :]
    el = sensor.elevations_rad()
    pose = pose_at(col_t if cfg.motion_distortion else np.full(1, t_end))
    height = sensor.mount_height_m if mount is None or mount.height_m is None else mount.height_m
    dz = laser_vertical_offsets(sensor)
    if len(pose) == 3 and (mount is None or not mount.tilted):
        origins, dirs, world_az = _flat_rays(pose, az, el, dz, height)
    else:
        origins, dirs, world_az = _rays_3d(pose, az, el, dz, height, mount or SensorMount())
    return SweepRays(az, el, dz, col_t, origins, dirs, world_az.ravel())


def sweep(
    sensor: SensorModel,
    cfg: LidarConfig,
    pose_at,
    casters: list[RayCaster],
    t_end: float,
    rng: np.random.Generator,
    *,
    mount: SensorMount | None = None,
    cast_mask=None,
) -> LidarSweep:
    """Simulate the revolution that ends at ``t_end``.

    ``pose_at(times)`` gives the vehicle's pose (world frame, arrays) at the given
    times: ``(x, y, yaw)`` on flat ground, or ``(x, y, yaw, z, pitch)`` with the road
    height under the vehicle and its pitch (right-handed about its y axis).  The
    sensor sits ``mount.height_m`` (default: the sensor's ``mount_height_m``) above
    the road, tilted by the mount.

    ``cast_mask(azimuth_rad, elevation_rad, vertical_offset_m)`` -> bool (n_cols, n_beams),
    if given, picks the rays that are cast; the others return nothing.  Every random
    draw is made for all rays, so a cast ray's return is the one the full sweep gives
    (:mod:`lidarodom.sim.image_rays`: the rays a data image can use).
    """
    rays = sweep_rays(sensor, cfg, pose_at, t_end, rng, mount)
    az = rays.azimuth_rad
    if cast_mask is None:
        hits = cast_nearest(casters, rays.origins, rays.directions, sensor.max_range_m, ray_azimuth=rays.world_azimuth)
    else:
        idx = np.flatnonzero(cast_mask(az, rays.elevation_rad, rays.vertical_offset_m))
        part = cast_nearest(
            casters, rays.origins[idx], rays.directions[idx], sensor.max_range_m, ray_azimuth=rays.world_azimuth[idx]
        )
        hits = Hits(np.full(az.size, np.inf, np.float32), np.full(az.size, -1, np.int16), np.zeros(az.size, np.float32))
        hits.range_m[idx], hits.material[idx], hits.cos_incidence[idx] = part.range_m, part.material, part.cos_incidence
    ranges, refl = _returns(sensor, cfg, hits, rng)
    ranges = ranges.reshape(az.shape)
    _apply_faults(cfg, ranges, az)
    el, dz = rays.elevation_rad, rays.vertical_offset_m
    return LidarSweep(ranges, refl.reshape(az.shape), np.ascontiguousarray(az), el, dz, rays.column_times, float(t_end))


def _flat_rays(pose, az, el, dz, height):
    """Rays of a level sensor on flat ground (the original model, bit for bit).

    Written straight into (n_cols, n_beams, 3) float32 arrays: float64 products cast
    to float32 on store, as the ravelled copies they replaced.
    """
    x, y, yaw = pose
    ce, se = np.cos(el)[None, :], np.sin(el)[None, :]
    world_az = az + np.asarray(yaw)[:, None]
    dirs = np.empty((*az.shape, 3), np.float32)
    np.multiply(ce, np.cos(world_az), out=dirs[..., 0])
    np.multiply(ce, np.sin(world_az), out=dirs[..., 1])
    dirs[..., 2] = se
    origins = np.empty((*az.shape, 3), np.float32)
    origins[..., 0] = np.asarray(x)[:, None]
    origins[..., 1] = np.asarray(y)[:, None]
    origins[..., 2] = height + dz[None, :]
    return origins.reshape(-1, 3), dirs.reshape(-1, 3), world_az


def _rays_3d(pose, az, el, dz, height, mount: SensorMount):
    """Rays from the full pose: vehicle yaw and pitch on the road, then the tilted mount."""
    x, y, yaw = (np.asarray(a, float) for a in pose[:3])
    z, pitch = (np.asarray(a, float) for a in pose[3:]) if len(pose) == 5 else (np.zeros_like(x), np.zeros_like(x))
    n = az.shape[0]
    x, y, yaw, z, pitch = (np.broadcast_to(a, (n,)) for a in (x, y, yaw, z, pitch))
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    # R_world_vehicle = Rz(yaw) @ Ry(pitch), one per column.
    r_wv = np.empty((n, 3, 3))
    r_wv[:, 0] = np.c_[cy * cp, -sy, cy * sp]
    r_wv[:, 1] = np.c_[sy * cp, cy, sy * sp]
    r_wv[:, 2] = np.c_[-sp, np.zeros(n), cp]
    r_ws = r_wv @ mount_rotation(mount)
    ce, se = np.cos(el)[None, :], np.sin(el)[None, :]
    local = np.stack([ce * np.cos(az), ce * np.sin(az), np.broadcast_to(se, az.shape)], axis=-1)  # (n, beams, 3)
    dirs = np.einsum("cij,cbj->cbi", r_ws, local)
    centre = np.c_[x, y, z] + r_wv[:, :, 2] * height  # the sensor's origin
    origins = centre[:, None, :] + r_ws[:, None, :, 2] * dz[None, :, None]
    world_az = np.arctan2(dirs[..., 1], dirs[..., 0])
    return (
        np.ascontiguousarray(origins.reshape(-1, 3), np.float32),
        np.ascontiguousarray(dirs.reshape(-1, 3), np.float32),
        world_az,
    )


def _apply_faults(cfg: LidarConfig, ranges: np.ndarray, az: np.ndarray) -> None:
    """Dead lasers and blocked sectors return nothing (in place)."""
    if cfg.dead_lasers:
        ranges[:, [b for b in cfg.dead_lasers if b < ranges.shape[1]]] = 0.0
    for start, width in cfg.blocked_sectors_deg:
        rel = np.mod(np.degrees(az) - start, 360.0)
        ranges[rel < width] = 0.0


def _returns(sensor: SensorModel, cfg: LidarConfig, hits, rng):
    """Detection, noise and quantisation: (ranges with 0 = none, reflectivity bytes)."""
    n = len(hits.range_m)
    draws = rng.random((3, n), dtype=np.float32)  # detection, reflectivity noise, retro strength
    noise = rng.standard_normal(n, dtype=np.float32)
    sigma = sensor.range_noise_std_m if cfg.range_noise_std_m is None else cfg.range_noise_std_m
    return _returns_kernel(
        hits.range_m,
        hits.material,
        hits.cos_incidence,
        MATERIAL_ALBEDO,
        MATERIAL_RETRO,
        draws,
        noise,
        float(sigma),
        float(cfg.detection_range_m),
        float(cfg.dropout_probability),
        float(cfg.reflectivity_noise),
        float(sensor.range_resolution_m),
        float(sensor.min_range_m),
        float(sensor.max_range_m),
    )


@numba.njit(cache=True)
def _returns_kernel(
    r, material, cos_inc, albedo_of, retro_of, draws, noise, sigma, det_range, dropout, refl_noise, res, r_min, r_max
):
    """One pass over the rays (see the module docstring for the model); a ray's albedo and
    retro-reflection are those of its material (``material`` >= 0 wherever ``r`` is finite)."""
    n = r.shape[0]
    ranges = np.zeros(n, np.float32)
    refl = np.zeros(n, np.uint8)
    for i in range(n):
        if not np.isfinite(r[i]):
            continue  # into the sky or beyond range
        retro = retro_of[material[i]]
        albedo = albedo_of[material[i]]
        signal = 1.0 if retro else albedo * cos_inc[i]
        q = signal / (0.1 * (r[i] / det_range) ** 2)
        if draws[0, i] >= (1.0 - np.exp(-q * q)) * (1.0 - dropout):
            continue
        noisy = np.round((r[i] + sigma * noise[i]) / res) * res
        if noisy < r_min or noisy > r_max:
            continue
        ranges[i] = noisy
        if retro:
            refl[i] = np.uint8(np.round(180.0 + 75.0 * draws[2, i]))
        else:
            # Uniform noise of the same spread as the configured 1-sigma (cheaper than a second normal).
            v = 100.0 * albedo * (0.6 + 0.4 * cos_inc[i]) + refl_noise * 3.4641 * (draws[1, i] - 0.5)
            refl[i] = np.uint8(np.round(min(max(v, 1.0), 100.0)))
    return ranges, refl


@numba.njit(cache=True)
def _points_kernel(ranges, reflectivity, azimuth, elevation, dz):
    """float32 (N, 4) points of the returns, in column-major (firing) order."""
    n_cols, n_beams = ranges.shape
    n = 0
    for c in range(n_cols):
        for b in range(n_beams):
            if ranges[c, b] > 0:
                n += 1
    out = np.empty((n, 4), np.float32)
    ce, se = np.cos(elevation), np.sin(elevation)
    k = 0
    for c in range(n_cols):
        for b in range(n_beams):
            r = ranges[c, b]
            if r > 0:
                a = azimuth[c, b]
                out[k, 0] = r * ce[b] * np.cos(a)
                out[k, 1] = r * ce[b] * np.sin(a)
                out[k, 2] = r * se[b] + dz[b]
                out[k, 3] = reflectivity[c, b] / 255.0
                k += 1
    return out
