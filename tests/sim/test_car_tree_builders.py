"""The one car and the one tree every part of the simulator builds: their shape and their random draws."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.sim.meshes import MATERIAL_ID, MeshBuilder, TreeShape, add_car, add_tree, car_boxes, car_parts, draw_car


def test_a_car_is_a_body_and_a_cabin_towards_its_rear():
    body, cabin = car_parts(4.0, 1.8)
    assert (body.along, body.height, body.size, body.material) == (0.0, 0.6, (4.0, 1.8, 0.8), None)
    assert cabin.along == pytest.approx(-0.6) and cabin.height == 1.25 and cabin.material == "car_glass"
    assert cabin.size == pytest.approx((2.2, 1.7, 0.5))


def test_a_car_heading_north_has_its_cabin_south_of_its_centre():
    mb = MeshBuilder()
    add_car(mb, (10.0, 5.0), np.pi / 2, length=4.0, width=1.8, paint="car_dark")
    v, f, m = mb.build()
    assert len(f) == 24 and list(np.unique(m)) == sorted([MATERIAL_ID["car_dark"], MATERIAL_ID["car_glass"]])
    cabin = v[8:].mean(axis=0)
    np.testing.assert_allclose(cabin, [10.0, 4.4, 1.25], atol=1e-12)
    assert v[:8, 2].min() == pytest.approx(0.2) and v[8:, 2].max() == pytest.approx(1.5)


def test_the_vectorised_cars_are_the_cars_one_by_one():
    poses = np.array([[0.0, 0.0, 0.3], [5.0, -2.0, 2.0]])
    centres, sizes, yaws = car_boxes(poses, np.array([4.0, 4.6]), np.array([1.7, 1.9]))
    for k, (x, y, yaw) in enumerate(poses):
        for j, part in enumerate(car_parts([4.0, 4.6][k], [1.7, 1.9][k])):
            expected = [x + np.cos(yaw) * part.along, y + np.sin(yaw) * part.along, part.height]
            np.testing.assert_allclose(centres[2 * k + j], expected, atol=1e-12)
            np.testing.assert_allclose(sizes[2 * k + j], part.size, atol=1e-12)
    assert list(yaws) == [0.3, 0.3, 2.0, 2.0]


def test_draw_car_draws_length_width_paint_in_that_order():
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    length, width, paint = draw_car(rng)
    assert length == ref.uniform(3.8, 4.8) and width == ref.uniform(1.7, 1.9)
    assert paint == ("car_dark" if ref.random() < 0.5 else "car_light")
    given = draw_car(np.random.default_rng(5), length=4.2)
    assert given[0] == 4.2 and given[1] == np.random.default_rng(5).uniform(1.7, 1.9)  # no length drawn


@pytest.mark.parametrize(("shape", "draws"), [(TreeShape(), 3), (TreeShape(trunk_radius_m=0.2), 2)])
def test_a_tree_draws_trunk_radius_crown_and_stands_on_its_ground(shape, draws):
    rng, ref = np.random.default_rng(1), np.random.default_rng(1)
    mb = MeshBuilder()
    add_tree(mb, (3.0, 4.0), rng, shape=shape, z=2.0)
    trunk = ref.uniform(*shape.trunk_m)
    _ = ref.uniform(*shape.trunk_radius_m) if draws == 3 else None
    crown = ref.uniform(*shape.crown_m)
    assert rng.random() == ref.random(), "exactly the draws of the shape, in order"
    v, _f, m = mb.build()
    bark = v[:12]  # a six-sided prism
    assert bark[:, 2].min() == 2.0 and bark[:, 2].max() == pytest.approx(2.0 + trunk)
    np.testing.assert_allclose(v[12:].mean(axis=0), [3.0, 4.0, 2.0 + trunk + 0.7 * crown], atol=1e-12)  # the crown
    assert np.ptp(v[12:, 0]) == pytest.approx(np.ptp(v[12:, 2]) / 0.8)  # as wide as it is 1.25 x tall
    assert set(np.unique(m)) == {MATERIAL_ID["bark"], MATERIAL_ID["foliage"]}
