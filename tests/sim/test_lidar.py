"""The sensor model: walls at known ranges, motion distortion, azimuth phase, losses, the data image."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.image import make_image
from lidarodom.sensors import HDL64E, VLP16
from lidarodom.sim.lidar import LidarConfig, sweep
from lidarodom.sim.meshes import MeshBuilder
from lidarodom.sim.raycast import RayCaster

EXACT = LidarConfig(dropout_probability=0.0, range_noise_std_m=0.0, random_phase=False)


def _scene(*boxes) -> RayCaster:
    """Boxes given as (center, size, material)."""
    mb = MeshBuilder()
    for center, size, material in boxes:
        mb.add_box(center, size, 0.0, material)
    return RayCaster(*mb.build())


def _standing(x=0.0, y=0.0, yaw=0.0):
    def pose_at(t):
        n = len(t)
        return np.full(n, x), np.full(n, y), np.full(n, yaw)

    return pose_at


def test_a_wall_ahead_appears_at_its_range():
    # Wall face at x = 20 m, the sensor at the origin, 1.8 m up.
    caster = _scene(((20.5, 0.0, 2.0), (1.0, 40.0, 8.0), "facade"))
    sw = sweep(VLP16, EXACT, _standing(), [caster], 0.1, np.random.default_rng(0))
    pts = sw.points()
    ahead = np.abs(np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))) < 20
    assert ahead.sum() > 1000
    assert np.abs(pts[ahead, 0] - 20.0).max() < 0.002  # 2 mm range quantum
    assert not np.any(np.degrees(np.arctan2(pts[:, 1], pts[:, 0])) > 60)  # nothing where there is nothing


def test_a_wall_on_the_left_appears_in_the_data_image():
    # Wall face at y = +10 m (left), long enough to fill the left 150-degree sector's middle.
    caster = _scene(((0.0, 10.25, 2.0), (200.0, 0.5, 12.0), "facade"))
    sw = sweep(
        VLP16, EXACT.model_copy(update={"random_phase": True}), _standing(), [caster], 0.1, np.random.default_rng(1)
    )
    image = make_image(sw.points())
    # Row 1 is the +1 degree beam; column 75 covers azimuth 90..91 degrees, the nearest point is ~straight left.
    r_expected = 10.0 / np.cos(np.radians(1.0))
    v_expected = np.log(r_expected) / np.log(100.0)
    assert image[1, 75] == pytest.approx(v_expected, abs=2e-4)
    # The right sector sees nothing at all: r_max everywhere.
    assert np.all(image[:, 150:] == 1.0)


def test_motion_distortion_follows_the_firing_time():
    caster = _scene(((30.5, 0.0, 2.0), (1.0, 60.0, 8.0), "facade"))
    speed = 10.0

    def moving(t):
        t = np.asarray(t, float)
        return speed * t, np.zeros_like(t), np.zeros_like(t)

    t_end = 1.0
    distorted = sweep(VLP16, EXACT, moving, [caster], t_end, np.random.default_rng(0))
    straight = sweep(
        VLP16, EXACT.model_copy(update={"motion_distortion": False}), moving, [caster], t_end, np.random.default_rng(0)
    )
    # The column facing forward fires half a revolution after the cut at the back.
    col = int(np.argmin(np.abs(distorted.azimuth_rad[:, 0])))
    t_fire = distorted.column_times[col]
    assert t_end - t_fire == pytest.approx(0.05, abs=0.001)
    beam = list(VLP16.beam_elevations_deg).index(1)
    cos_el = np.cos(np.radians(1.0))
    assert distorted.ranges_m[col, beam] * cos_el == pytest.approx(30.0 - speed * t_fire, abs=0.003)
    assert straight.ranges_m[col, beam] * cos_el == pytest.approx(30.0 - speed * t_end, abs=0.003)


def test_each_revolution_starts_at_its_own_azimuth():
    caster = _scene(((20.5, 0.0, 2.0), (1.0, 40.0, 8.0), "facade"))
    firsts = {
        sweep(VLP16, LidarConfig(), _standing(), [caster], 0.1 * k, np.random.default_rng(k)).first_azimuth_deg
        for k in range(1, 11)
    }
    assert len(firsts) > 3
    assert all(179.8 < a <= 180.0 for a in firsts)
    fixed = {
        sweep(VLP16, EXACT, _standing(), [caster], 0.1 * k, np.random.default_rng(k)).first_azimuth_deg
        for k in range(1, 4)
    }
    assert len(fixed) == 1


def test_dark_and_grazing_surfaces_return_less_and_counts_vary():
    cfg = LidarConfig()
    bright = _scene(((0.0, 50.25, 2.0), (200.0, 0.5, 40.0), "facade"))
    dark = _scene(((0.0, 50.25, 2.0), (200.0, 0.5, 40.0), "car_dark"))
    n_bright = [len(sweep(VLP16, cfg, _standing(), [bright], 0.1, np.random.default_rng(k)).points()) for k in range(3)]
    n_dark = len(sweep(VLP16, cfg, _standing(), [dark], 0.1, np.random.default_rng(0)).points())
    assert n_dark < 0.8 * min(n_bright)
    assert len(set(n_bright)) == 3  # the point count varies from revolution to revolution
    # The road: steep beams return from it, the -3 degree beam meets it at 34 m and 3 degrees, and mostly fails.
    road = _scene(((0.0, 0.0, -0.5), (400.0, 400.0, 1.0), "asphalt"))
    sw = sweep(VLP16, cfg, _standing(), [road], 0.1, np.random.default_rng(0))
    returned = (sw.ranges_m > 0).mean(axis=0)
    beams = list(VLP16.beam_elevations_deg)
    assert returned[beams.index(-15)] > 0.95
    assert returned[beams.index(-3)] < 0.5
    lossless = cfg.model_copy(update={"detection_range_m": 1e6, "dropout_probability": 0.0})
    sw = sweep(VLP16, lossless, _standing(), [road], 0.1, np.random.default_rng(0))
    assert (sw.ranges_m[:, beams.index(-3)] > 0).mean() == 1.0


def test_range_noise_has_the_sensor_spread():
    caster = _scene(((20.5, 0.0, 2.0), (1.0, 40.0, 8.0), "facade"))
    cfg = LidarConfig(dropout_probability=0.0, random_phase=False)
    pts = sweep(VLP16, cfg, _standing(), [caster], 0.1, np.random.default_rng(0)).points()
    ahead = np.abs(np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))) < 20
    err = pts[ahead, 0] - 20.0
    assert abs(np.mean(err)) < 0.005
    assert np.std(err) == pytest.approx(VLP16.range_noise_std_m, rel=0.15)


def test_hdl64e_sweeps_its_64_beams():
    caster = _scene(((20.5, 0.0, 2.0), (1.0, 40.0, 30.0), "facade"))
    sw = sweep(HDL64E, EXACT, _standing(), [caster], 0.1, np.random.default_rng(0))
    assert sw.ranges_m.shape == (int(round(360 / HDL64E.azimuth_resolution_deg)), 64)  # 2,083 firings at 10 Hz
    el = np.degrees(np.arctan2(sw.points()[:, 2], np.hypot(*sw.points()[:, :2].T)))
    assert len(np.unique(np.round(el, 1))) > 50
    # Mounted as on the KITTI car: the road lies 1.73 m below the sensor.
    road = _scene(((0.0, 0.0, -0.5), (400.0, 400.0, 1.0), "asphalt"))
    pts = sweep(HDL64E, EXACT, _standing(), [road], 0.1, np.random.default_rng(0)).points()
    assert np.median(pts[:, 2]) == pytest.approx(-1.73, abs=0.003)
