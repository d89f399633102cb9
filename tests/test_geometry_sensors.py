"""Rigid transforms and the sensor models."""

from __future__ import annotations

import numpy as np
import pytest

from _shared import polar_points
from lidarodom.geometry import (
    invert_transforms,
    kitti_line_to_transform,
    relative_transforms,
    transform_from_xy_yaw,
    transform_points,
    yaw_of,
)
from lidarodom.image import PAPER_SPEC, make_image
from lidarodom.sensors import (
    HDL64E,
    VLP16,
    SensorMismatchError,
    SensorModel,
    get_sensor,
    list_sensors,
    packet_sensors,
    sensor_rule,
)


def test_inverse_and_relative_transforms():
    T = transform_from_xy_yaw(np.array([1.0, 4.0]), np.array([2.0, -1.0]), np.array([0.3, -1.2]), z=0.5)
    np.testing.assert_allclose(invert_transforms(T) @ T, np.tile(np.eye(4), (2, 1, 1)), atol=1e-12)
    D = relative_transforms(T)
    np.testing.assert_allclose(T[0] @ D[0], T[1], atol=1e-12)
    np.testing.assert_allclose(yaw_of(D), [-1.5])


def test_transform_points_keeps_extra_columns():
    T = transform_from_xy_yaw(1.0, 0.0, np.pi / 2)
    assert T.shape == (4, 4)
    out = transform_points(T, np.array([[1.0, 0.0, 0.0, 0.7]]))
    np.testing.assert_allclose(out, [[1.0, 1.0, 0.0, 0.7]], atol=1e-12)


def test_kitti_line_to_transform():
    T = kitti_line_to_transform(np.arange(12.0))
    assert T.shape == (4, 4) and T[0, 3] == 3.0 and T[2, 0] == 8.0 and T[3, 3] == 1.0
    assert kitti_line_to_transform(np.zeros((5, 12))).shape == (5, 4, 4)
    with pytest.raises(ValueError, match="12 numbers"):
        kitti_line_to_transform(np.zeros(11))


def test_sensor_models_match_their_data_sheets():
    assert list_sensors() == ["hdl32e", "hdl64e", "os1-128", "os1-64", "puck-hires", "vlp16", "vlp32c"]
    assert VLP16.n_beams == 16 and sorted(VLP16.beam_elevations_deg) == list(range(-15, 16, 2))
    assert VLP16.points_per_revolution == 28_800 and VLP16.sweep_period_s == pytest.approx(0.1)
    assert get_sensor("hdl32e").n_beams == 32
    assert HDL64E.n_beams == 64 and max(HDL64E.beam_elevations_deg) == 2.0
    assert min(HDL64E.beam_elevations_deg) == pytest.approx(-24.33)
    assert get_sensor("kitti") is HDL64E and get_sensor("HDL64") is HDL64E
    vlp32c = get_sensor("vlp32c")
    assert vlp32c.n_beams == 32 and (min(vlp32c.beam_elevations_deg), max(vlp32c.beam_elevations_deg)) == (-25, 15)
    assert sorted(get_sensor("puck-hires").beam_elevations_deg)[::15] == [-10.0, 10.0]
    # one table: the live packet formats are those of the Velodyne models, none for the HDL-64E (not decoded live)
    assert sorted(packet_sensors()) == ["hdl32e", "puck-hires", "vlp16", "vlp32c"]
    assert VLP16.packets.factory_bytes == (0x22,) and VLP16.packets.firings_per_packet == 24
    with pytest.raises(ValueError, match="unknown sensor"):
        get_sensor("ouster")
    with pytest.raises(ValueError):
        SensorModel(**{**VLP16.model_dump(), "beam_elevations_deg": (95.0,)})


def test_each_paper_row_holds_exactly_one_vlp16_beam():
    # SPEC: on a VLP-16 the paper's 8 rows take exactly one beam each (+3 ... -11 deg).
    rows = np.floor((PAPER_SPEC.elevation_top_deg - np.array(VLP16.beam_elevations_deg)) / PAPER_SPEC.row_height_deg)
    inside = sorted(int(r) for r in rows if 0 <= r < PAPER_SPEC.n_rows)
    assert inside == list(range(8))
    # ...and a full VLP-16 revolution against a cylinder wall fills every pixel from a real return.
    az = np.arange(0, 360, VLP16.azimuth_resolution_deg) + 0.037
    el = np.array(VLP16.beam_elevations_deg, dtype=float)
    A, E = np.meshgrid(az, el)
    pts = polar_points(A.ravel(), E.ravel(), (8.0 / np.cos(np.radians(E))).ravel())  # wall 8 m away horizontally
    img = make_image(pts)
    assert np.all(img < 1.0)


def test_the_sensor_rule_refuses_a_single_sensor_model_on_another_sensor():
    with pytest.raises(SensorMismatchError, match=r"vlp16 scans, the data \(rec\) holds hdl64e.*--any-sensor"):
        sensor_rule(["vlp16"], ["hdl64e"], where="rec")
    (warning,) = sensor_rule(["vlp16"], ["hdl64e"], where="rec", any_sensor=True)
    assert "another beam layout" in warning


def test_the_sensor_rule_only_warns_for_a_multi_sensor_model():
    (warning,) = sensor_rule(["vlp16", "hdl32e"], ["hdl64e", "vlp16"], where="rec")
    assert "2 sensors" in warning and "not on hdl64e" in warning and "vlp16 (" not in warning


@pytest.mark.parametrize(
    ("trained", "data"), [([], ["hdl64e"]), (["vlp16"], []), (["vlp16"], [""]), (["vlp16"], ["vlp16"])]
)
def test_the_sensor_rule_has_nothing_to_say_without_a_mismatch(trained, data):
    assert sensor_rule(trained, data, where="rec") == []
