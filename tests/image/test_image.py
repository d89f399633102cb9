"""Known answers and properties of the data image (docs/conventions.md, 'The data image')."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _shared import KITTI_MINI_SEQUENCES, polar_points
from lidarodom.image import PAPER_SPEC, ImageSpec, get_spec, list_specs, make_image, make_pair, mirror_image
from lidarodom.image._reference import make_image_reference
from lidarodom.sources.kitti import read_kitti_bin


def v_of(r: float) -> float:
    """The log normalisation of SPEC step 6 for the paper's r_min = 1, r_max = 100."""
    return min(max(math.log(r) / math.log(100.0), 0.0), 1.0)


def test_default_spec_is_the_papers():
    s = ImageSpec()
    assert (s.r_min, s.r_max, s.n_rows, s.n_cols, s.shape) == (1.0, 100.0, 8, 300, (8, 300))
    assert s.sectors_deg == ((15.0, 165.0), (195.0, 345.0))
    np.testing.assert_allclose(s.row_centres_deg(), [3, 1, -1, -3, -5, -7, -9, -11])
    assert s.is_mirror_symmetric


def test_point_lands_in_expected_pixel_with_expected_value():
    # azimuth 100.5 deg -> left sector column floor(100.5 - 15) = 85; elevation -5 -> row floor(9 / 2) = 4
    img = make_image(polar_points(100.5, -5.0, 10.0))
    assert img.dtype == np.float32 and img.shape == (8, 300)
    assert img[4, 85] == pytest.approx(0.5, abs=1e-7)  # ln 10 / ln 100
    # right sector: azimuth 200.5 -> column 150 + floor(5.5) = 155; elevation +3 -> row 0
    img = make_image(polar_points(200.5, 3.0, 20.0))
    assert img[0, 155] == pytest.approx(v_of(20.0), abs=1e-6)
    assert np.all(img[1:] == 1.0) and np.all(img[0, :150] == 1.0)


@pytest.mark.parametrize(
    ("az", "el", "row", "col"),
    [(15.5, 3.9, 0, 0), (164.5, -11.9, 7, 149), (195.5, 0.5, 1, 150), (344.5, -0.5, 2, 299), (90.0, 2.5, 0, 75)],
)
def test_pixel_indices_at_sector_and_row_extremes(az, el, row, col):
    img = make_image(polar_points(az, el, 5.0))
    expected = np.ones((8, 300), dtype=np.float32)
    sector = slice(0, 150) if col < 150 else slice(150, 300)
    expected[row, sector] = v_of(5.0)  # a lone pixel extends across its sector row
    np.testing.assert_allclose(img, expected, atol=1e-6)
    assert img[row, col] == pytest.approx(v_of(5.0), abs=1e-6)


def test_nearest_return_wins_in_a_pixel():
    pts = polar_points([100.2, 100.4, 100.8], [-5.0, -5.5, -4.5], [8.0, 5.0, 30.0])
    assert make_image(pts)[4, 85] == pytest.approx(v_of(5.0), abs=1e-6)


def test_interpolation_between_and_beyond_valid_pixels():
    pts = polar_points([100.5, 110.5], [-5.0, -5.0], [10.0, 20.0])  # columns 85 and 95
    row = make_image(pts)[4, :150]
    expected_r = np.interp(np.arange(150), [85, 95], [10.0, 20.0])  # linear in range, flat beyond
    np.testing.assert_allclose(row, [v_of(r) for r in expected_r], atol=1e-6)
    assert row[90] == pytest.approx(v_of(15.0), abs=1e-6)
    assert np.all(make_image(pts)[4, 150:] == 1.0)  # the other sector is not interpolated into


def test_sectors_are_interpolated_separately():
    pts = polar_points([160.5, 200.5], [-5.0, -5.0], [10.0, 50.0])  # columns 145 and 155
    row = make_image(pts)[4]
    assert np.all(row[:150] == pytest.approx(v_of(10.0), abs=1e-6))
    assert np.all(row[150:] == pytest.approx(v_of(50.0), abs=1e-6))


@pytest.mark.parametrize(
    ("r", "expected"), [(1.0, 0.0), (100.0, 1.0), (10.0, 0.5), (math.sqrt(10.0), 0.25), (250.0, 1.0)]
)
def test_log_normalisation(r, expected):
    assert make_image(polar_points(90.5, 0.5, r))[1, 75] == pytest.approx(expected, abs=1e-6)


def test_points_nearer_than_r_min_are_dropped():
    assert np.all(make_image(polar_points(90.5, 0.5, 0.99)) == 1.0)


@pytest.mark.parametrize("az", [0.0, 5.0, 14.9, 165.1, 180.0, 194.9, 345.1, 359.5])
def test_front_and_rear_wedges_are_ignored(az):
    assert np.all(make_image(polar_points(az, -5.0, 5.0)) == 1.0)


@pytest.mark.parametrize("el", [4.5, 10.0, -12.5, -20.0, 89.0, -89.0])
def test_points_outside_the_rows_are_ignored(el):
    assert np.all(make_image(polar_points(90.5, el, 5.0)) == 1.0)


@pytest.mark.parametrize(
    "scan", [np.zeros((0, 3)), np.zeros((0, 4), np.float32), np.full((5, 3), np.nan), polar_points(0.0, 0.0, 5.0)]
)
def test_scan_without_valid_points_gives_the_all_r_max_image(scan):
    img = make_image(scan)
    assert img.shape == (8, 300) and img.dtype == np.float32 and np.all(img == 1.0)


def test_non_finite_points_are_dropped_not_propagated():
    pts = np.vstack([polar_points(90.5, 0.5, 10.0), [[np.nan, 1.0, 0.0], [np.inf, 0.0, 0.0], [1.0, -np.inf, 0.0]]])
    img = make_image(pts)
    assert np.all(np.isfinite(img)) and img[1, 75] == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((4, 2)), "shape"),
        (np.zeros(12), "shape"),
        (np.zeros((4, 3), np.int32), "dtype"),
        ([[1.0, 2.0, 3.0]], "numpy array"),
    ],
)
def test_wrong_shape_or_dtype_raises_a_clear_error(bad, message):
    with pytest.raises(ValueError, match=message):
        make_image(bad)


def test_extra_columns_are_ignored_and_dtypes_agree():
    rng = np.random.default_rng(0)
    pts = polar_points(rng.uniform(0, 360, 3000), rng.uniform(-13, 5, 3000), rng.uniform(0.5, 120, 3000))
    with_intensity = np.hstack([pts, rng.uniform(0, 1, (3000, 2))])
    np.testing.assert_array_equal(make_image(pts), make_image(with_intensity))
    diff = np.abs(make_image(pts.astype(np.float32)) - make_image(pts))
    assert (diff > 1e-4).mean() < 0.005  # only rare near-edge points may move with float32 angles


def test_fast_path_matches_the_straightforward_numpy_image_on_random_scans():
    rng = np.random.default_rng(1)
    for n in (1, 10, 500, 20000):
        pts = polar_points(rng.uniform(0, 360, n), rng.uniform(-14, 6, n), rng.uniform(0.2, 150, n))
        np.testing.assert_allclose(make_image(pts), make_image_reference(pts), atol=1e-6)


@pytest.mark.parametrize("seq", KITTI_MINI_SEQUENCES)
def test_fast_path_matches_reference_on_real_kitti_scans(kitti_mini, seq):
    pts = read_kitti_bin(kitti_mini / "dataset" / "sequences" / seq / "velodyne" / "000003.bin")
    fast, ref = make_image(pts), make_image_reference(pts)
    assert fast.min() >= 0.0 and fast.max() <= 1.0
    assert (np.abs(fast - ref) > 1e-6).sum() <= 3  # at most a few pixels from points on a bin edge


def test_make_pair_stacks_t_then_t_minus_1():
    a, b = np.zeros((8, 300), np.float32), np.ones((8, 300), np.float32)
    pair = make_pair(a, b)
    assert pair.shape == (2, 8, 300) and pair.dtype == np.float32
    assert np.all(pair[0] == 0) and np.all(pair[1] == 1)
    with pytest.raises(ValueError, match="same shape"):
        make_pair(a, np.ones((8, 299)))


def test_mirror_image_flips_columns_of_images_pairs_and_batches():
    img = np.arange(2400, dtype=np.float32).reshape(8, 300)
    np.testing.assert_array_equal(mirror_image(img), img[:, ::-1])
    batch = np.stack([np.stack([img, img + 1])] * 3)
    np.testing.assert_array_equal(mirror_image(batch)[2, 1], (img + 1)[:, ::-1])
    np.testing.assert_array_equal(mirror_image(mirror_image(batch)), batch)


def _off_edges(values: np.ndarray, step: float, offset: float = 0.0, tol: float = 1e-3) -> np.ndarray:
    frac = np.mod(values - offset, step)
    return (frac > tol) & (frac < step - tol)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 600),
    spec_name=st.sampled_from(["paper", "vlp16_rows", "full360", "half_degree"]),
)
def test_mirror_of_image_equals_image_of_mirrored_scan(seed, n, spec_name):
    spec = get_spec(spec_name)
    rng = np.random.default_rng(seed)
    az, el, r = rng.uniform(0, 360, n), rng.uniform(-18, 18, n), rng.uniform(0.5, 130, n)
    keep = _off_edges(az, spec.column_width_deg) & _off_edges(el, spec.row_height_deg)
    pts = polar_points(az[keep], el[keep], r[keep])
    mirrored = pts * np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(mirror_image(make_image(pts, spec=spec)), make_image(mirrored, spec=spec), atol=1e-6)


def test_named_specs_have_their_shapes():
    assert list_specs()[0] == "paper"
    shapes = {name: get_spec(name).shape for name in list_specs()}
    assert shapes == {"paper": (8, 300), "vlp16_rows": (16, 300), "full360": (8, 360), "half_degree": (8, 600)}
    assert all(get_spec(n).is_mirror_symmetric for n in list_specs())
    with pytest.raises(ValueError, match="unknown image spec"):
        get_spec("nope")


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(r_min=10.0, r_max=5.0),
        dict(sectors_deg=((10.0, 20.5),)),
        dict(sectors_deg=((100.0, 50.0),)),
        dict(n_rows=60),
        dict(colour="red"),
    ],
)
def test_invalid_specs_are_rejected(kwargs):
    with pytest.raises(ValueError):
        ImageSpec(**kwargs)


def test_spec_round_trips_through_json():
    spec = get_spec("half_degree")
    assert ImageSpec.model_validate_json(spec.model_dump_json()) == spec
    np.testing.assert_allclose(
        PAPER_SPEC.denormalise(PAPER_SPEC.normalise(np.array([1.0, 7.0, 100.0]))), [1.0, 7.0, 100.0]
    )
