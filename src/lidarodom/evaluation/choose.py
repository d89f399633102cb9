"""What an evaluation runs on: the store (built from a recording where need be), the held-out
sequences of it, the scans a selection keeps, and the checks that refuse the rest."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from lidarodom.data.dataset import PairDataset, check_spec
from lidarodom.data.store import Store, open_store
from lidarodom.errors import LidarodomError
from lidarodom.inference.row_check import check_stored_rows
from lidarodom.sensors import sensor_rule
from lidarodom.sources.selection import Selection, pick_sequences, scan_range, select_sequences

__all__ = [
    "REPORT_FILES",
    "EvaluateError",
    "check_held_out",
    "check_image_rows",
    "check_report_folder",
    "check_sensors",
    "choose_dataset",
    "open_or_build_store",
    "selected_frame_ranges",
    "trained_on",
    "training_areas",
]

log = logging.getLogger(__name__)

REPORT_FILES = ("metrics.json", "report.md", "report.html", "store")  # what marks a report folder as ours


class EvaluateError(LidarodomError, ValueError):
    """An evaluation cannot run as asked; the message names the file or flag."""


def open_or_build_store(
    data: str | os.PathLike, spec, out_dir: Path, *, fmt: str = "auto", selection: Selection | None = None
) -> Store:
    """A store as it is, or any readable recording converted on the fly with ``spec`` into OUT/store.

    OUT/store is built afresh for each evaluation (into a temporary folder, then renamed),
    so a report never counts the transitions of a recording evaluated before.  ``selection``:
    only the scans it keeps of a recording are built (a store's are chosen by
    :func:`selected_frame_ranges`).
    """
    data = Path(data)
    if (data / "store.json").is_file():
        store = open_store(data)
        check_spec(spec, store)
        return store
    import shutil
    import tempfile

    from lidarodom.data.build import build_store
    from lidarodom.sources import open_source

    sequences = select_sequences(open_source(data, fmt), selection, where=str(data))
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_dir, prefix=".store-"))
    try:
        build_store(sequences, tmp / "store", spec=spec)
        shutil.rmtree(out_dir / "store", ignore_errors=True)  # the previous evaluation's: ours
        os.replace(tmp / "store", out_dir / "store")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return open_store(out_dir / "store")


def check_report_folder(out: Path, *, force: bool = False) -> None:
    """EvaluateError unless ``out`` is new, empty or a report folder (``force``: any folder)."""
    if out.exists() and not out.is_dir():
        raise EvaluateError(f"--out {out}: is a file, not a folder; choose a report folder")
    if force or not out.is_dir():
        return
    names = [p.name for p in out.iterdir() if not p.name.startswith(".")]
    if names and not any(n in REPORT_FILES for n in names):
        raise EvaluateError(
            f"--out {out}: not a report folder (it holds {', '.join(sorted(names)[:4])}); choose a new folder, "
            "or pass --force to write the report into it"
        )


def check_image_rows(dataset: PairDataset) -> None:
    """ElevationBandError naming the rows of the model's image that no return reached in the first
    scans of an evaluated sequence: the sensor does not cover them, and the network never saw such
    an image.  The rule and message of ``predict``'s row check."""
    for k in dataset.sequence_indices:
        check_stored_rows(dataset.store, dataset.store.sequences[k])


def check_sensors(ckpt, store: Store, *, any_sensor: bool = False) -> list[str]:
    """The one sensor rule (:func:`lidarodom.sensors.sensor_rule`) for a checkpoint and a store: the warnings
    to record; SensorMismatchError (a ValueError) for a single-sensor model on another sensor's data."""
    return sensor_rule(ckpt.sensors, store.sensors, where=str(store.root), any_sensor=any_sensor)


def choose_dataset(
    store: Store,
    roles: list[str] | None,
    spec,
    split: dict | None = None,
    *,
    frame_ranges: dict[str, tuple[int, int]] | None = None,
) -> tuple[PairDataset, str]:
    """The run's recorded test part on the store it was split on, else the test sequences when the store
    marks any, else every sequence; with ``frame_ranges`` (:func:`selected_frame_ranges`), those pairs.

    Never the drives the model trained on (:func:`check_held_out`); a run split without a test part
    is refused, naming ``--split``, where it would score the sequences that trained or validated it.
    """
    split = split or {}
    if frame_ranges is not None:
        dataset = PairDataset(store, roles=roles, frame_ranges=frame_ranges, mirror=False, spec=spec)
        check_held_out(split, store, [store.sequences[k] for k in dataset.sequence_indices])
        return dataset, "the selected scans" + (f" of roles {roles}" if roles else "")
    test = {n: tuple(r) for n, r in split.get("parts", {}).get("test", {}).items()}
    if roles is None and test:
        keys, held = split.get("keys", {}), {store.label(s): s.key for s in store.sequences}
        if all(held.get(n) == keys.get(n) for n in test):  # the very store the run was split on
            return PairDataset(store, frame_ranges=test, mirror=False, spec=spec), "the run's test split"
    if roles is None:
        roles = ["test"] if any(s.role == "test" for s in store.sequences) else None
    what = f"roles {roles}" if roles else "every sequence"
    dataset = PairDataset(store, roles=roles, mirror=False, spec=spec)
    chosen = [store.sequences[k] for k in dataset.sequence_indices]
    if split.get("parts") and not test:
        _refuse_split_without_test(split, store, chosen)
    check_held_out(split, store, chosen)
    return dataset, what


def _refuse_split_without_test(split: dict, store: Store, chosen) -> None:
    """EvaluateError naming --split when a chosen sequence is in the train or validation part of a run
    split without a test part (``seq:01,02/05``): it used to score every sequence, silently."""
    keys = split.get("keys", {})
    used = {keys.get(n) for part in ("train", "val") for n in split["parts"].get(part, {})}
    names = [store.label(s) for s in chosen if s.key in used]
    if names:
        raise EvaluateError(
            f"{store.root}: the run was split --split {split.get('spec', split.get('description'))} with no test "
            f"part, and {', '.join(names)} trained or validated it. Evaluate on held-out data (or --role of "
            "held-out sequences), or train with a test part (--split seq:TRAIN/VAL/TEST, or --split time)"
        )


def trained_on(split: dict, seq) -> bool:
    """Whether the split record says ``seq`` trained: by key (``train_keys``), and by name and key (older
    runs' records, which a head refit extends with ``train_keys``)."""
    if seq.key in split.get("train_keys", ()):
        return True
    keys, train_roles = split.get("keys", {}), set(split.get("train_roles") or [])
    trained_names = set(split.get("parts", {}).get("train", {}))
    trained = seq.name in trained_names or (split.get("kind") == "roles" and seq.role in train_roles)
    return keys.get(seq.name) == seq.key and trained


def check_held_out(split: dict | None, store: Store, sequences) -> None:
    """EvaluateError naming the chosen sequences the model trained on (or refitted its head on): scored,
    they would flatter it; ``calibrate`` refuses them by the same rule."""
    names = [s.name for s in sequences if trained_on(split or {}, s)]
    if names:
        which = f"sequence {names[0]} is one" if len(names) == 1 else f"sequences {', '.join(names)} are ones"
        raise EvaluateError(
            f"{store.root}: {which} the model trained on (or refitted its head on): scores there would "
            "flatter it. Give held-out data, or --role to choose the held-out sequences"
        )


def training_areas(store: Store) -> set[str]:
    """The area tags of the store's training sequences (role ``train``): the places a model saw."""
    return {str(a) for s in store.sequences if s.role == "train" for a in np.unique(s.areas) if str(a)}


def selected_frame_ranges(store: Store, selection: Selection | None) -> dict[str, tuple[int, int]] | None:
    """{sequence label: (first, last)} frame numbers at t of the pairs whose two scans ``selection`` keeps
    (as ``predict``: the first kept scan of a sequence ends no pair); None when it keeps everything."""
    if selection is None or selection.is_everything:
        return None
    labels = [store.label(s) for s in store.sequences]
    ranges = {}
    for k in pick_sequences(labels, selection.sequence, where=str(store.root)):
        frames = np.asarray(store.sequences[k].frames)
        where = f"{store.root}: sequence {labels[k]}"
        start, stop = scan_range(len(frames), n_scans=selection.n_scans, jump=selection.jump, where=where)
        first = int(frames[start + 1]) if stop - start > 1 else int(frames[start]) + 1  # one scan: no pair
        ranges[labels[k]] = (first, int(frames[stop - 1]))
    return ranges
