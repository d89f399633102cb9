"""Where a store may be written: what its folder may hold, and every refusal, decided before writing.

:func:`check_target` is the one check of a target folder, for ``build``, ``merge`` and
``simulate --store`` alike; :class:`~lidarodom.data.store_writer.StoreWriter` runs it before it
creates anything.  A store's own entries are ``store.json``, ``seq-*/``, ``simulations/``, a
``.lock`` holding :data:`LOCK_MARKER`, and temporary ``.tmp-seq-*/`` folders holding
:data:`TEMP_MARKER`: a writer sweeps only those, so a user's own folder that happens to be
named ``.tmp-seq-mine`` is never deleted, and a ``.lock`` lidarodom did not write is never
overwritten, not even with ``--force``.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from lidarodom.data.store import IMAGE_DTYPES, Store, StoreError, spec_difference
from lidarodom.image import SPECS, ImageSpec

__all__ = [
    "LOCK_MARKER",
    "TEMP_MARKER",
    "StoreFlags",
    "check_sensor_mix",
    "check_target",
    "make_temp_folder",
    "own_temp",
]

LOCK_MARKER = "lidarodom-store lock\n"
# Inside every temporary folder a writer makes, so that only those are ever swept: a user's
# own folder named .tmp-seq-* has no such file.
TEMP_MARKER, TEMP_TEXT = ".lidarodom-temporary", "a lidarodom-store temporary folder; removed by the next build\n"
_OWN_ENTRIES = (".lock", "simulations")  # besides store.json, seq-*/ and its own .tmp-seq-*/


def make_temp_folder(root: Path, name: str) -> Path:
    """A new, marked temporary folder ``root/.tmp-NAME-PID-RANDOM`` (never an existing one).

    Not ``tempfile.mkdtemp``: its folders are private (0700), and this one becomes the sequence.
    """
    while True:
        tmp = Path(root) / f".tmp-{name}-{os.getpid()}-{secrets.token_hex(4)}"
        with contextlib.suppress(FileExistsError):
            tmp.mkdir()
            (tmp / TEMP_MARKER).write_text(TEMP_TEXT)
            return tmp


def own_temp(path: Path) -> bool:
    """A temporary folder a writer made (and a killed one left): named ``.tmp-seq-*`` and marked."""
    marker = path / TEMP_MARKER
    return path.name.startswith(".tmp-seq-") and path.is_dir() and marker.is_file() and _text(marker) == TEMP_TEXT


def _text(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return "unreadable"


@dataclass(frozen=True)
class StoreFlags:
    """The command-line flags a command offers for what its messages advise (None: it has none)."""

    out: str = "--out"
    force: str | None = "--force"
    mix: str | None = "--mix-sensors"
    spec: str | None = "--spec"
    dtype: str | None = "--image-dtype"


DEFAULT_FLAGS = StoreFlags()  # build's flags


def check_target(
    root: str | os.PathLike,
    *,
    spec: ImageSpec,
    image_dtype: str,
    force: bool = False,
    flags: StoreFlags = DEFAULT_FLAGS,
    sensors: Iterable[str] = (),
    mix_sensors: bool = False,
) -> Store | None:
    """Every refusal of writing a store at ``root``, decided before anything is written.

    StoreError unless ``root`` can take a store of ``spec`` and ``image_dtype`` with sequences of
    ``sensors``: a new folder, an empty one, a store of the same spec and dtype, or what a killed
    build left (any other folder only with ``force``, and a ``.lock`` that is not lidarodom's never).
    Returns the existing store (its files unchecked: a writer rebuilds broken ones) or None.
    """
    root = Path(root)
    if image_dtype not in IMAGE_DTYPES:
        raise StoreError(f"--image-dtype {image_dtype}: unknown; use one of {', '.join(IMAGE_DTYPES)}")
    if root.exists() and not root.is_dir():
        raise StoreError(f"{root}: exists and is not a folder; choose another {flags.out}")
    if not force:
        _check_own_folder(root, flags)
    _check_lock_file(root, flags)
    existing = Store(root, check_files=False) if (root / "store.json").is_file() else None
    if existing is not None:
        _check_existing(existing, spec, image_dtype, flags)
    check_sensor_mix(root, existing.sensors if existing else [], sensors, mix_sensors=mix_sensors, flags=flags)
    return existing


def _check_existing(existing: Store, spec: ImageSpec, image_dtype: str, flags: StoreFlags) -> None:
    root, name = existing.root, existing.spec.name
    if existing.spec != spec:
        same_name = flags.spec and SPECS.get(name) == existing.spec
        raise StoreError(
            f"{root}: the store was built with ImageSpec {name!r}, not {spec.name!r} "
            f"({spec_difference(existing.spec, spec)}); choose another {flags.out}"
            + (f", or pass {flags.spec} {name}" if same_name else "")
        )
    if existing.image_dtype != image_dtype:
        raise StoreError(
            f"{root}: the store holds {existing.image_dtype} images, not {image_dtype}; choose another {flags.out}"
            + (f", or pass {flags.dtype} {existing.image_dtype}" if flags.dtype else "")
        )


def check_sensor_mix(
    root: Path, held: Iterable[str], adding: Iterable[str], *, mix_sensors: bool, flags: StoreFlags = DEFAULT_FLAGS
) -> None:
    """Refuse to mix sensors in one store (their scans differ; a model trained on both is neither's)."""
    held = sorted({str(s) for s in held if s})
    known = set(held) | {str(s) for s in adding if s}
    if len(known) > 1 and not mix_sensors:
        raise StoreError(
            f"{root}: would mix sensors {', '.join(sorted(known))}"
            + (f" (the store holds {', '.join(held)})" if held else "")
            + f"; put each sensor's recordings into its own {flags.out}"
            + (f", or pass {flags.mix}" if flags.mix else "")
        )


def _check_own_folder(root: Path, flags: StoreFlags) -> None:
    """StoreError unless ``root`` is absent, empty, a store or what a killed build of one leaves."""
    if not root.is_dir() or (root / "store.json").is_file():
        return  # a new folder, or a store (checked when opened)
    foreign = [p.name for p in sorted(root.iterdir()) if p.name not in _OWN_ENTRIES and not own_temp(p)]
    lock = root / ".lock"
    if lock.is_file() and _text(lock) not in ("", LOCK_MARKER):
        foreign.insert(0, ".lock")
    if foreign:
        shown = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
        raise StoreError(
            f"{root}: exists and is not a lidarodom store (it holds {shown}); choose a new {flags.out}"
            + (f", or pass {flags.force} to add a store to this folder" if flags.force else "")
        )


def _check_lock_file(root: Path, flags: StoreFlags) -> None:
    """A ``.lock`` that lidarodom did not write is someone else's: never overwritten, not even with --force."""
    lock = root / ".lock"
    if lock.exists() and (not lock.is_file() or _text(lock) not in ("", LOCK_MARKER)):
        raise StoreError(
            f"{lock}: is not a lidarodom store lock (another program's file?), and a store needs that name; "
            "lidarodom never overwrites it"
            + (f", even with {flags.force}" if flags.force else "")
            + f": move it away, or choose another {flags.out}"
        )
