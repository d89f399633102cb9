"""The role split of a store that also holds sequences without a role (a merge): those train too, by time."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from _synthetic_store import synthetic_drive
from lidarodom.data.store import open_store
from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec
from lidarodom.training.config import DataConfig
from lidarodom.training.split import make_split, split_datasets

PLAN = [
    ("train0", "train", 40),
    ("train1", "train", 20),
    ("test", "test", 20),
    ("drive", "", 30),
    ("calib", "calibration", 10),
]


def _store(root, plan):
    spec = ImageSpec()
    with StoreWriter(root, spec=spec) as writer:
        for k, (name, role, n) in enumerate(plan):
            images, times, labels = synthetic_drive(n, spec, k)
            tags = {"name": name, "role": role, "path": str(root / name), "format": "synthetic"}
            seq = writer.sequence(f"s{k:04d}", tags)
            seq.append(images, times, np.arange(n), np.full(n, "A"))
            seq.commit(labels, label_source="synthetic")
    return open_store(root)


def _pairs(dataset) -> set[tuple[str, int]]:
    info = dataset.pair_info()
    return set(zip(info["sequence"].tolist(), info["frame_to"].tolist()))


def test_a_store_of_roles_alone_splits_as_before(tmp_path):
    store = _store(tmp_path / "roles", PLAN[:3])
    record = make_split(store, DataConfig())
    assert "parts" not in record and record["train_keys"] == ["s0000", "s0001"]


@pytest.mark.parametrize("val_split", ["time", "sequence"])
def test_roleless_sequences_train_by_time_and_the_roles_keep_their_pairs(tmp_path, caplog, val_split):
    cfg = DataConfig(val_split=val_split, val_sequences=["train1"] if val_split == "sequence" else [])
    plain = _store(tmp_path / "plain", PLAN[:3])
    mixed = _store(tmp_path / "mixed", PLAN)
    with caplog.at_level(logging.WARNING, logger="lidarodom.training.split"):
        record = make_split(mixed, cfg)
    assert "1 sequence(s) not used: calib (role 'calibration')" in record["description"]
    assert "calib" in caplog.text and "1 sequence(s) not used" in caplog.text
    assert "sequence(s) without a role (drive) by time" in record["description"]
    assert record["train_keys"] == ["s0000", "s0001", "s0003"]
    ranges = record["parts"]
    assert ranges["train"]["drive"] == [1, 21] and ranges["val"]["drive"] == [22, 25]  # 29 pairs: 21 / 4 / 4
    assert ranges["test"]["drive"] == [26, 29] and "calib" not in str(ranges)
    mixed_parts = split_datasets(mixed, cfg, record)
    plain_parts = split_datasets(plain, cfg, make_split(plain, cfg))
    for got, want in zip(mixed_parts, plain_parts):  # the role sequences: the very pairs of the role split
        assert {p for p in _pairs(got) if p[0] != "drive"} == _pairs(want)
    assert record["pairs"] == {
        "train": plain_parts[0].n_pairs + 21,
        "val": plain_parts[1].n_pairs + 4,
        "test": plain_parts[2].n_pairs + 4,
    }
