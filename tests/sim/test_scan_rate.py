"""A drive's own scan rate (``DriveConfig.rotation_hz``): frame times, sweep, writers, pcap."""

from __future__ import annotations

import json

import numpy as np
import pytest
from pydantic import ValidationError
from typer.testing import CliRunner

from lidarodom.cli import app
from lidarodom.sensors import HDL64E, VLP16
from lidarodom.sim import DriveConfig, RoadConfig, SimConfig, Simulation, write_kitti_dataset
from lidarodom.sim.lidar import n_columns, sensor_at_rate
from lidarodom.sim.pcap import DECODER_CUT_ANGLE_DEG, PCAP_EPOCH_S, write_vlp16_pcap


def _fields(rates, n_frames=4, seed=5) -> SimConfig:
    """Short VLP-16 drives on a road through fields, one per rate (no town: quick to plan)."""
    drives = [
        DriveConfig(sequence=f"{i:02d}", n_frames=n_frames, skip_s=5.0, road=RoadConfig(kind="fields"), rotation_hz=r)
        for i, r in enumerate(rates)
    ]
    return SimConfig(seed=seed, drives=drives)


@pytest.mark.parametrize("bad", [0.0, -10.0, 4.9, 20.5, 100.0, float("nan"), float("inf")])
def test_a_rate_outside_5_to_20_hz_is_refused(bad):
    with pytest.raises(ValidationError, match="rotation_hz"):
        DriveConfig(rotation_hz=bad)


def test_the_rates_a_drive_may_take():
    assert DriveConfig().rotation_hz is None
    assert DriveConfig(rotation_hz=20).rotation_hz == 20.0
    assert [DriveConfig(rotation_hz=r).rotation_hz for r in (5.0, 7.5, 12.0, 20.0)] == [5.0, 7.5, 12.0, 20.0]
    # A drive at its sensor's own rate dumps as before the field existed (configs, hashes, store folders kept).
    assert "rotation_hz" not in DriveConfig().model_dump(mode="json")
    assert DriveConfig(rotation_hz=5.0).model_dump()["rotation_hz"] == 5.0
    assert DriveConfig(**DriveConfig(rotation_hz=5.0).model_dump()) == DriveConfig(rotation_hz=5.0)


def test_the_azimuth_step_scales_with_the_rate():
    assert sensor_at_rate(VLP16, None) is VLP16 and sensor_at_rate(VLP16, 10.0) is VLP16
    for hz, step, cols in ((5.0, 0.1, 3600), (10.0, 0.2, 1800), (20.0, 0.4, 900)):
        s = sensor_at_rate(VLP16, hz)
        assert s.rotation_hz == hz and s.sweep_period_s == pytest.approx(1 / hz)
        assert s.azimuth_resolution_deg == pytest.approx(step) and n_columns(s) == cols
        assert s.name == "vlp16" and s.beam_elevations_deg == VLP16.beam_elevations_deg
    assert sensor_at_rate(HDL64E, 5.0).azimuth_resolution_deg == pytest.approx(0.0864)  # its data sheet's 0.09


def test_the_default_rate_and_10_hz_give_the_same_frames():
    a, b = Simulation(_fields([None])), Simulation(_fields([10.0]))
    assert a.drives[0].sensor is VLP16
    np.testing.assert_array_equal(a.drives[0].frame_times, b.drives[0].frame_times)
    np.testing.assert_array_equal(a.drives[0].T_world_lidar, b.drives[0].T_world_lidar)
    for k in (0, 3):
        fa, fb = a.render(0, k), b.render(0, k)
        assert fa.time_s == fb.time_s and fa.speed == fb.speed
        np.testing.assert_array_equal(fa.points, fb.points)
        np.testing.assert_array_equal(fa.sweep.column_times, fb.sweep.column_times)
        np.testing.assert_array_equal(fa.sweep.azimuth_rad, fb.sweep.azimuth_rad)


def test_frames_and_sweeps_follow_the_drives_rate(tmp_path):
    sim = Simulation(_fields([20.0, 5.0]))
    for i, (period, step) in enumerate(((0.05, 0.4), (0.2, 0.1))):
        drive = sim.drives[i]
        np.testing.assert_allclose(drive.frame_times, period * np.arange(1, 5), rtol=1e-12)  # end of each sweep
        frame = sim.render(i, 2)
        sw = frame.sweep
        assert sw.ranges_m.shape == (round(360 / step), 16) and len(frame.points) > 1000
        np.testing.assert_allclose(np.degrees(np.diff(sw.azimuth_rad[:, 0])), -step, atol=1e-9)  # clockwise
        # One revolution over one period, ending at the scan time (motion distortion follows it) ...
        assert sw.column_times[0] >= frame.time_s - period and sw.column_times[-1] < frame.time_s
        np.testing.assert_allclose(np.diff(sw.column_times), period / sw.ranges_m.shape[0], rtol=1e-6)
        # ... starting at a random phase within one azimuth step of the cut.
        assert 180.0 - step < sw.first_azimuth_deg <= 180.0
        lag = np.degrees(sw.azimuth_rad[0, 0] - sw.azimuth_rad[0, 15])
        assert lag == pytest.approx(15 * step / 24)  # the lasers' firing lag, as an angle at this rate
    phases = {sim.render(0, k).sweep.first_azimuth_deg for k in range(4)}
    assert len(phases) == 4
    manifest = write_kitti_dataset(sim, tmp_path / "out", scans=False)
    assert manifest["sweep_period_s"] is None  # the drives differ: each sequence has its own
    for entry, hz in zip(manifest["sequences"], (20.0, 5.0)):
        assert entry["rotation_hz"] == hz and entry["sweep_period_s"] == pytest.approx(1 / hz)
        assert entry["duration_s"] == pytest.approx(4 / hz)
        times = np.loadtxt(tmp_path / "out" / "dataset" / "sequences" / entry["sequence"] / "times.txt")
        np.testing.assert_allclose(times, np.arange(1, 5) / hz, rtol=1e-6)
    config = json.loads((tmp_path / "out" / "manifest.json").read_text())["config"]
    assert Simulation(SimConfig(**config)).drives[1].sensor.rotation_hz == 5.0


def test_a_20_hz_pcap_is_refused_naming_the_drive(tmp_path):
    sim = Simulation(_fields([10.0, 20.0], n_frames=2))
    with pytest.raises(ValueError, match=r"sequence 01 turns at 20 Hz, 900 firings .* 37\.5 packets"):
        write_kitti_dataset(sim, tmp_path / "out", pcap=True)
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_the_cli_refuses_a_20_hz_pcap_before_planning(tmp_path):
    result = CliRunner().invoke(app, ["simulate", "--preset", "envelope", "--pcap", "--out", str(tmp_path / "x")])
    assert result.exit_code != 0 and "20 Hz" in result.output and "sequence" in result.output
    assert "planning" not in result.output and not (tmp_path / "x").exists()


def test_a_5_hz_pcap_decodes_back_to_the_frames(tmp_path):
    vd = pytest.importorskip("velodyne_decoder")
    sim = Simulation(_fields([5.0], n_frames=3))
    frames = [sim.render(0, k) for k in range(3)]
    path = tmp_path / "v.pcap"
    assert write_vlp16_pcap(path, [f.sweep for f in frames]) == 3 * 3600 // 24  # 150 packets a revolution
    config = vd.Config(model=vd.Model.VLP16, min_range=0.0, max_range=300.0)
    config.cut_angle = DECODER_CUT_ANGLE_DEG
    scans = list(vd.read_pcap(str(path), config))
    assert [len(pc) for _, pc in scans] == [len(f.points) for f in frames]
    np.testing.assert_allclose([st.host - PCAP_EPOCH_S for st, _ in scans], [f.time_s for f in frames], atol=1e-4)
    decoded, ours = np.vstack([pc for _, pc in scans]), np.vstack([f.points for f in frames])
    assert np.abs(np.linalg.norm(decoded[:, :3], axis=1) - np.linalg.norm(ours[:, :3], axis=1)).max() < 0.002
    d_az = np.angle(np.exp(1j * (np.arctan2(decoded[:, 1], decoded[:, 0]) - np.arctan2(ours[:, 1], ours[:, 0]))))
    assert np.degrees(np.abs(d_az)).max() < 0.0101
