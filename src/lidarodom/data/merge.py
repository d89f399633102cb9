"""Copy the sequences of stores into another store: one training set out of several (docs/store.md).

Training reads one store; to train on, say, the ``paper`` preset's hour in town and the
``wide`` preset's roads, copy both into one store.  Sequences are copied as stored (their
images, labels, roles and provenance unchanged, so a sequence's figures are the same in
either store); what the target already holds (the same key) is left as it is.  Each copy
goes into a temporary folder that is renamed into place before it is listed, so a killed
merge leaves no sequence that looks complete.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from pathlib import Path

from lidarodom.data.store import Store, StoreError, open_store
from lidarodom.data.store_writer import StoreWriter
from lidarodom.io_utils import atomic_write_text

__all__ = ["CopiedSequence", "merge_stores"]

log = logging.getLogger(__name__)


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
    each source's drives); a name that no source holds is an error.

    All sources need the target's ImageSpec and image dtype (the first source's, for a new
    target); sensors are not mixed unless ``mix_sensors``.  Sequence names may repeat across
    sources (two drives named ``00``): a store tells sequences apart by key.
    """
    stores = [s if isinstance(s, Store) else open_store(s) for s in sources]
    if not stores:
        raise StoreError("merge: no source store given")
    out = Path(out)
    for s in stores:
        if s.root.resolve() == out.resolve():
            raise StoreError(f"{s.root}: a store cannot be merged into itself; choose another --out")
    if sequences is not None:
        missing = set(sequences) - {seq.name for s in stores for seq in s.sequences}
        if missing:
            raise StoreError(f"merge: no source store holds sequence(s) {', '.join(sorted(missing))}")
    first = stores[0]
    rows: list[CopiedSequence] = []
    with StoreWriter(out, spec=first.spec, image_dtype=first.image_dtype, force=force, mix_sensors=mix_sensors) as w:
        for store in stores:
            _check_compatible(store, w)
            w.check_sensors(store.sensors)
            for seq in store.sequences:
                if sequences is not None and seq.name not in sequences:
                    continue
                status = "already in store" if w.has(seq.key) else "copied"
                if status == "copied":
                    _copy_sequence(store, seq.entry, w)
                rows.append(CopiedSequence(str(store.root), seq.name, seq.key, seq.role, seq.n_frames, status))
    return rows


def _check_compatible(store: Store, writer: StoreWriter) -> None:
    if store.spec != writer.spec:
        raise StoreError(
            f"{store.root}: ImageSpec {store.spec.name!r} ({store.index['spec']}) differs from the target "
            f"{writer.root}'s {writer.spec.name!r}; images of two specs cannot train one model"
        )
    if store.image_dtype != writer.image_dtype:
        raise StoreError(
            f"{store.root}: holds {store.image_dtype} images, the target {writer.root} {writer.image_dtype}; "
            "rebuild one of them with the other's --image-dtype"
        )


def _copy_sequence(store: Store, entry: dict, writer: StoreWriter) -> None:
    """Copy one sequence folder under a temporary name, rename it into place, then list it."""
    source = store.root / entry["dir"]
    tmp = writer.root / f".tmp-{entry['dir']}-{os.getpid()}"  # swept by the next writer if we are killed
    target = writer.root / entry["dir"]
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(source, tmp)
        meta = tmp / "meta.json"
        if meta.is_file():  # keep the copy's own record of where it came from
            info = json.loads(meta.read_text())
            info["copied_from"] = str(store.root)
            atomic_write_text(meta, json.dumps(info, indent=1))
        shutil.rmtree(target, ignore_errors=True)  # an orphan of a killed merge: never listed
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    writer.add_copied({**entry, "copied_from": str(store.root)})
    log.info("copied %s (%s) from %s", entry["name"], entry["key"], store.root)
