"""Copy the sequences of stores into another store: one training set out of several (docs/store.md).

Training reads one store; to train on, say, the ``paper`` preset's hour in town and the
``wide`` preset's roads, copy both into one store.  Sequences are copied as stored (their
images, labels, roles and provenance unchanged, so a sequence's figures are the same in
either store); what the target already holds (the same key) is left as it is.  Each copy
goes into a temporary folder that is renamed into place before it is listed, so a killed
merge leaves no sequence that looks complete; every refusal is decided before the target is
touched, and a merge that fails midway unlists and removes what it copied.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from pathlib import Path

from lidarodom.data.store import Store, StoredSequence, StoreError, open_store, spec_difference
from lidarodom.data.store_target import StoreFlags, check_target, make_temp_folder
from lidarodom.data.store_writer import StoreWriter
from lidarodom.io_utils import atomic_write_text

__all__ = ["CopiedSequence", "merge_stores", "summary"]

log = logging.getLogger(__name__)
MERGE_FLAGS = StoreFlags(spec=None, dtype=None)  # merge takes spec and dtype from its sources


@dataclass
class CopiedSequence:
    """One row of the merge summary."""

    source: str  # the store it came from
    name: str
    key: str
    role: str
    n_frames: int
    status: str  # copied | already in store


def merge_stores(
    sources: Iterable[str | os.PathLike | Store],
    out: str | os.PathLike,
    *,
    mix_sensors: bool = False,
    force: bool = False,
    sequences: Collection[str] | None = None,
) -> list[CopiedSequence]:
    """Copy every sequence of ``sources`` into the store ``out`` (created, or appended to).

    ``sequences``: copy only the sequences of these names (e.g. ``{"00", "03"}``: two of
    each source's drives); a name that no source holds, or none at all, is an error.

    All sources need the target's ImageSpec and image dtype (the first source's, for a new
    target); sensors are not mixed unless ``mix_sensors``.  Sequence names may repeat across
    sources (two drives named ``00``): a store tells sequences apart by key.  Every refusal
    (a source's files cut off or of another shape included) is decided before ``out`` is
    touched, and a copy that fails midway is undone: the target is left as it was.
    """
    stores = [s if isinstance(s, Store) else open_store(s) for s in sources]  # checks every file's header
    if not stores:
        raise StoreError("merge: no source store given")
    out = Path(out)
    chosen = _chosen(stores, out, sequences)
    first = stores[0]
    for store in stores[1:]:
        _check_compatible(store, first)
    target = check_target(
        out,
        spec=first.spec,
        image_dtype=first.image_dtype,
        force=force,
        flags=MERGE_FLAGS,
        sensors=[seq.sensor for _, seq in chosen],
        mix_sensors=mix_sensors,
    )
    held = {s.key for s in target.sequences} if target is not None else set()
    rows: list[CopiedSequence] = []
    writer = StoreWriter(
        out, spec=first.spec, image_dtype=first.image_dtype, force=force, mix_sensors=mix_sensors, flags=MERGE_FLAGS
    )
    with writer as w:
        try:
            for store, seq in chosen:
                status = "already in store" if seq.key in held or w.has(seq.key) else "copied"
                if status == "copied":
                    _copy_sequence(store, seq.entry, w)
                rows.append(CopiedSequence(str(store.root), seq.name, seq.key, seq.role, seq.n_frames, status))
        except Exception:
            w.rollback()  # nothing half-merged: the target is as it was
            raise
    return rows


def _chosen(stores: list[Store], out: Path, sequences: Collection[str] | None) -> list[tuple[Store, StoredSequence]]:
    """The (store, sequence) pairs to copy, in order; StoreError for a bad selection or a store merged into itself."""
    for s in stores:
        if s.root.resolve() == out.resolve():
            raise StoreError(f"{s.root}: a store cannot be merged into itself; choose another --out")
    if sequences is not None:
        if not sequences:
            raise StoreError("merge: --sequences names no sequence; give names such as 00,03, or leave it out")
        missing = set(sequences) - {seq.name for s in stores for seq in s.sequences}
        if missing:
            raise StoreError(f"merge: no source store holds sequence(s) {', '.join(sorted(missing))}")
    return [(s, seq) for s in stores for seq in s.sequences if sequences is None or seq.name in sequences]


def _check_compatible(store: Store, first: Store) -> None:
    if store.spec != first.spec:
        raise StoreError(
            f"{store.root}: ImageSpec {store.spec.name!r} differs from {first.root}'s {first.spec.name!r} "
            f"({spec_difference(store.spec, first.spec)}); images of two specs cannot train one model"
        )
    if store.image_dtype != first.image_dtype:
        raise StoreError(
            f"{store.root}: holds {store.image_dtype} images, {first.root} {first.image_dtype}; "
            "rebuild one of them with the other's --image-dtype"
        )


def _copy_sequence(store: Store, entry: dict, writer: StoreWriter) -> None:
    """Copy one sequence folder under a temporary name, rename it into place, then list it."""
    source = store.root / entry["dir"]
    tmp = make_temp_folder(writer.root, entry["dir"])  # swept by the next writer if we are killed
    try:
        shutil.copytree(source, tmp, dirs_exist_ok=True)
        meta = tmp / "meta.json"
        if meta.is_file():  # keep the copy's own record of where it came from
            info = json.loads(meta.read_text())
            info["copied_from"] = str(store.root)
            atomic_write_text(meta, json.dumps(info, indent=1))
        writer.publish(tmp, {**entry, "copied_from": str(store.root)})
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("copied %s (%s) from %s", entry["name"], entry["key"], store.root)


def summary(rows: list[CopiedSequence], out: str | os.PathLike) -> tuple[dict, str]:
    """The table of what a merge copied into ``out`` (``summary_table``'s arguments) and its count line."""
    table = [(r.source, r.name, r.role or "-", f"{r.n_frames:,}", r.status) for r in rows]
    headers = ("from", "sequence", "role", "frames", "status")
    copied = sum(r.status == "copied" for r in rows)
    line = f"{copied} sequence(s) copied, {len(rows) - copied} already in {out}"
    return {"title": f"merged into {out}", "headers": headers, "rows": table, "right": ("frames",)}, line
