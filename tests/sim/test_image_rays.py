"""Casting only the rays a data image can use gives the same data image, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.image import get_spec, make_image
from lidarodom.sensors import get_sensor
from lidarodom.sim import DriveConfig, SimConfig, Simulation
from lidarodom.sim.image_rays import ImageRays
from lidarodom.sim.lidar import SensorMount, laser_vertical_offsets
from lidarodom.sim.to_store import stream_to_store

SPECS = ("paper", "vlp16_rows", "full360", "half_degree")


def _frames(sim: Simulation, every: int = 7):
    for i, drive in enumerate(sim.drives):
        yield from ((i, k) for k in range(0, drive.config.n_frames, every))


@pytest.mark.parametrize("spec_name", SPECS)
@pytest.mark.slow
def test_the_image_of_the_image_rays_is_the_image_of_the_whole_scan(tiny_sim, spec_name):
    spec = get_spec(spec_name)
    mask = ImageRays(spec)
    for i, k in _frames(tiny_sim):
        whole = tiny_sim.render(i, k).points
        part = tiny_sim.render(i, k, cast_mask=mask).points
        assert len(part) < len(whole) or spec_name == "full360"
        np.testing.assert_array_equal(make_image(part, spec=spec), make_image(whole, spec=spec))


@pytest.fixture(scope="module")
def tilted_sims():
    """Short drives with other sensors, a tilted mount and no distortion (the 3D ray path)."""
    mount = SensorMount(height_m=1.5, pitch_deg=2.5, roll_deg=-3.0)
    sims = []
    for sensor in ("hdl64e", "os1-128", "vlp16"):
        drive = DriveConfig(n_frames=6, skip_s=10.0, sensor=sensor, mount=mount)
        sims.append(Simulation(SimConfig(seed=5, sensor="mixed", drives=[drive])))
    return sims


@pytest.mark.parametrize("spec_name", ("paper", "vlp16_rows"))
@pytest.mark.slow
def test_the_same_holds_for_other_sensors_and_a_tilted_mount(tilted_sims, spec_name):
    spec = get_spec(spec_name)
    for sim in tilted_sims:
        for k in (0, 5):
            whole = sim.render(0, k).points
            part = sim.render(0, k, cast_mask=ImageRays(spec)).points
            np.testing.assert_array_equal(make_image(part, spec=spec), make_image(whole, spec=spec))


def test_the_rays_cast_return_what_the_whole_sweep_returns(tiny_sim):
    mask = ImageRays(get_spec("paper"))
    whole = tiny_sim.render(0, 12).sweep
    part = tiny_sim.render(0, 12, cast_mask=mask).sweep
    cast = mask(whole.azimuth_rad, whole.elevation_rad, whole.vertical_offset_m)
    np.testing.assert_array_equal(part.ranges_m[cast], whole.ranges_m[cast])
    np.testing.assert_array_equal(part.reflectivity[cast], whole.reflectivity[cast])
    assert not part.ranges_m[~cast].any()


def test_paper_image_of_a_vlp16_needs_8_lasers_over_300_degrees():
    sensor = get_sensor("vlp16")
    mask = ImageRays(get_spec("paper"))
    beams = mask.beams(sensor.elevations_rad(), laser_vertical_offsets(sensor))
    np.testing.assert_array_equal(np.sort(np.degrees(sensor.elevations_rad()[beams])).round(), np.arange(-11, 4, 2))
    azimuth = np.radians(np.arange(0.0, 360.0, 0.01))
    # Two 150-degree sectors, each widened by 0.05 degree at both ends.
    assert mask.azimuths(azimuth).mean() == pytest.approx(300.2 / 360.0, abs=1e-4)


def test_a_masked_render_is_reproducible_from_the_seed(tiny_sim):
    mask = ImageRays(get_spec("paper"))
    again = Simulation(tiny_sim.config)
    for i, k in ((0, 3), (1, 20)):
        first, second = tiny_sim.render(i, k, cast_mask=mask), again.render(i, k, cast_mask=mask)
        np.testing.assert_array_equal(first.points, second.points)


def test_stream_to_store_refuses_an_unknown_rays_choice(tiny_sim, tmp_path):
    with pytest.raises(ValueError, match="rays must be one of"):
        stream_to_store(tiny_sim, tmp_path / "store", rays="some")
