"""PairDataset: pairs inside sequences, gaps, mirror, splits, spec check, batches, DataLoader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _synthetic import write_kitti_sequence, write_manifest
from lidarodom.data.build import build_store
from lidarodom.data.dataset import PairDataset, SpecMismatchError, check_spec, split_by_time
from lidarodom.data.store import decode_images, open_store
from lidarodom.image import ImageSpec, get_spec, make_pair, mirror_image
from lidarodom.sources import open_source


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    write_kitti_sequence(root / "src", "00", n=8, yaw_rate=0.2)
    write_kitti_sequence(root / "src", "01", n=10, yaw_rate=-0.3, missing=(5,))
    write_manifest(
        root / "src",
        {"00": {"role": "train", "areas": ["A"] * 8}, "01": {"role": "test", "areas": ["A"] * 5 + ["B"] * 5}},
    )
    build_store(open_source(root / "src"), root / "s", workers=1)
    return open_store(root / "s")


def test_pairs_stay_inside_sequences_and_skip_gaps(store):
    ds = PairDataset(store)
    # 00: 7 pairs; 01: frames 0-4, 6-9 -> 4 + 3 pairs (4 -> 6 is a gap)
    assert len(ds) == 7 + 7
    info = ds.pair_info()
    assert np.all(info["frame_to"] - info["frame_from"] == 1)
    assert set(zip(info["sequence"], info["frame_to"])) >= {("01", 4), ("01", 7)}
    assert ("01", 6) not in set(zip(info["sequence"], info["frame_to"]))


def test_sample_is_channel_t_then_t_minus_1_with_its_label(store):
    ds = PairDataset(store, sequences=["01"])
    x, y = ds[0]
    s = store.sequence("01")
    expected = make_pair(decode_images(s.images[1:2])[0], decode_images(s.images[0:1])[0])
    assert x.dtype == torch.float32 and x.shape == (2, 8, 300) and y.shape == (2,)
    np.testing.assert_array_equal(x.numpy(), expected)
    np.testing.assert_allclose(y.numpy(), s.labels[1].astype(np.float32))


def test_mirror_doubles_deterministically(store):
    plain, mirrored = PairDataset(store), PairDataset(store, mirror=True)
    n = len(plain)
    assert len(mirrored) == 2 * n
    for i in (0, 5, n - 1):
        x, y = mirrored[i + n]
        x0, y0 = plain[i]
        np.testing.assert_array_equal(x.numpy(), mirror_image(x0.numpy()))
        assert y[0] == y0[0] and y[1] == -y0[1]
    assert mirrored.labels.shape == (2 * n, 2)


def test_get_batch_equals_single_items(store):
    ds = PairDataset(store, mirror=True)
    idx = [3, 0, len(ds) - 1, 9, 3]
    xb, yb = ds.get_batch(idx)
    for k, i in enumerate(idx):
        x, y = ds[i]
        assert torch.equal(xb[k], x) and torch.equal(yb[k], y)
    with pytest.raises(IndexError):
        ds.get_batch([len(ds)])


def test_splits_by_sequence_role_area_and_time(store):
    assert len(PairDataset(store, roles=["train"])) == 7
    assert len(PairDataset(store, roles=["test"])) == 7
    assert len(PairDataset(store, sequences=["00"])) == 7
    assert len(PairDataset(store, sequences=["01"], areas=["B"])) == 3
    early = PairDataset(store, time_range=(0.0, 0.45))
    assert len(early) == 4 + 4
    train, val = split_by_time(store, 0.5)
    a, b = train.pair_info(), val.pair_info()
    for name in ("00", "01"):  # no scan in both halves
        assert not set(a["frame_to"][a["sequence"] == name]) & set(b["frame_from"][b["sequence"] == name])
    with pytest.raises(ValueError, match="no sequence"):
        PairDataset(store, sequences=["77"])


def test_spec_mismatch_is_a_clear_error(store):
    check_spec(ImageSpec(), store)
    with pytest.raises(SpecMismatchError, match="sectors_deg"):
        check_spec(get_spec("full360"), store)
    with pytest.raises(SpecMismatchError):
        PairDataset(store, spec=get_spec("half_degree"))


def test_iter_batches_and_dataloader(store):
    ds = PairDataset(store, mirror=True)
    seen = torch.cat([y for _, y in ds.iter_batches(5, seed=1)])
    assert seen.shape == (len(ds), 2)
    np.testing.assert_allclose(np.sort(seen[:, 1].numpy()), np.sort(ds.labels[:, 1]))
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)
    x, y = next(iter(loader))
    assert x.shape == (4, 2, 8, 300) and y.shape == (4, 2)


def test_pickles_without_copying_images(store):
    import pickle

    ds = PairDataset(store, mirror=True)
    blob = pickle.dumps(ds)
    assert len(blob) < 20_000  # indices and labels only; 18 frames of images would be 86 kB
    again = pickle.loads(blob)
    assert torch.equal(again.get_batch([0, 20])[0], ds.get_batch([0, 20])[0])


@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_batches_from_other_image_dtypes(tmp_path, dtype):
    write_kitti_sequence(tmp_path / "src", "00", n=4)
    build_store(open_source(tmp_path / "src"), tmp_path / "s", workers=1, image_dtype=dtype)
    ds = PairDataset(tmp_path / "s", mirror=True)
    x, _ = ds.get_batch([0, 4])
    s = open_store(tmp_path / "s").sequences[0]
    np.testing.assert_array_equal(x[0, 0].numpy(), decode_images(s.images[1:2])[0])
    np.testing.assert_array_equal(x[1, 1].numpy(), mirror_image(decode_images(s.images[1:2])[0]))
