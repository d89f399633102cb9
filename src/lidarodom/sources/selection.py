"""Part of a recording: one sequence of it, the first N scans after skipping J (as kiss-icp's pipeline).

:func:`select_sequences` takes what :func:`lidarodom.open_source` returns and gives back
sequences with the same reader protocol: a random-access :class:`~lidarodom.sources.base.Sequence`
becomes a :class:`SelectedSequence` (``len``, ``seq[i]``, ``read_points(i)``, ``labels(kept)``,
``times``, ``frame_numbers``, ``areas`` of the selected scans only, index 0 being the first of
them; everything else the reader offers, its own attributes and methods included, read through);
a streaming reader (``__iter__`` without ``__len__``) becomes a :class:`SelectedStream` that
yields the selected items.  Frame *numbers* are the recording's own: scan 0 of a sequence
jumped by 2 is still frame 2 in every output.

Nothing is read to select: the scans stay on disk until a consumer reads them.
"""

from __future__ import annotations

import itertools
import operator
from dataclasses import dataclass

import numpy as np

from lidarodom.sources.base import Frame, Sequence, SourceError, TransitionLabels

__all__ = ["Selection", "SelectedSequence", "SelectedStream", "pick_sequences", "scan_range", "select_sequences"]


@dataclass(frozen=True)
class Selection:
    """``sequence``: the name (or index, when no sequence has that name) of the one sequence to keep,
    None for all; ``n_scans``: the first N scans after the jump (None: all that remain); ``jump``:
    the scans skipped at the start of each kept sequence."""

    sequence: str | int | None = None
    n_scans: int | None = None
    jump: int = 0

    def __post_init__(self) -> None:
        if self.n_scans is not None and (isinstance(self.n_scans, bool) or operator.index(self.n_scans) < 1):
            raise ValueError(f"n_scans must be a whole number >= 1 (None for all scans), not {self.n_scans!r}")
        if isinstance(self.jump, bool) or operator.index(self.jump) < 0:
            raise ValueError(f"jump must be a whole number >= 0, not {self.jump!r}")

    @property
    def is_everything(self) -> bool:
        """True when the selection keeps every scan of every sequence."""
        return self.sequence is None and self.n_scans is None and self.jump == 0

    def describe(self) -> str:
        """E.g. ``sequence 01, 5 scans after the first 2``; '' for everything."""
        parts = [f"sequence {self.sequence}"] if self.sequence is not None else []
        if self.n_scans is not None or self.jump:
            count = f"{self.n_scans} scans" if self.n_scans is not None else "the scans"
            parts.append(f"{count} after the first {self.jump}" if self.jump else f"the first {self.n_scans} scans")
        return ", ".join(parts)


def pick_sequences(names: list[str], sequence: str | int | None, *, where: str = "") -> list[int]:
    """The indices of ``names`` that ``sequence`` keeps: all for None, else the one of that name,
    else (a whole number) the one at that index; SourceError listing the names there are."""
    if sequence is None:
        return list(range(len(names)))
    text = str(sequence)
    if text in names:
        return [names.index(text)]
    try:
        index = int(text)
    except ValueError:
        index = None
    if index is not None and -len(names) <= index < len(names):
        return [index % len(names)]
    prefix = f"{where}: " if where else ""
    raise SourceError(
        f"{prefix}no sequence {text!r}; the sequences are {', '.join(names) or 'none'} "
        f"(give a name, or an index 0..{len(names) - 1})"
    )


def scan_range(length: int, *, n_scans: int | None, jump: int, where: str) -> tuple[int, int]:
    """(start, stop) of the scans kept of a sequence of ``length`` scans; SourceError naming ``where``
    and its length when the jump leaves none (``n_scans`` past the end keeps what there is, as kiss-icp)."""
    if jump >= length:
        raise SourceError(
            f"{where}: jump {jump} skips past the end: it has {length} scan(s), the jump must be below that"
        )
    stop = length if n_scans is None else min(length, jump + n_scans)
    return jump, stop


class SelectedSequence(Sequence):
    """Scans ``start .. stop-1`` of ``base``, as a sequence of their own (module docstring)."""

    def __init__(self, base: Sequence, start: int, stop: int) -> None:
        # no Sequence.__init__: skipped and warnings stay the base's, so a consumer sees the listing's counts
        self._base, self._start, self._stop = base, int(start), int(stop)
        self.times = np.asarray(base.times)[start:stop]
        self.frame_numbers = np.asarray(base.frame_numbers)[start:stop]
        areas = getattr(base, "areas", None)
        self.areas = None if areas is None else np.asarray(areas)[start:stop]

    def __getattr__(self, name: str):
        # only reached for what this class does not hold: the base reader's own attributes
        if name.startswith("__") or name in ("_base", "_start", "_stop"):
            raise AttributeError(name)
        return getattr(self._base, name)

    @property
    def base(self) -> Sequence:
        """The whole sequence this selection is part of."""
        return self._base

    @property
    def offset(self) -> int:
        """The base's index of this selection's scan 0."""
        return self._start

    def __len__(self) -> int:
        return self._stop - self._start

    def __getitem__(self, i: int) -> Frame:
        return Sequence.__getitem__(self, i)

    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= int(i) < n:
            raise IndexError(f"{self._base.name}: frame index {i} out of range for the {n} selected frames")
        return self._start + int(i) % n

    def read_points(self, i: int) -> np.ndarray:
        return self._base.read_points(self._index(i))

    def describe(self, i: int) -> str:
        return self._base.describe(self._index(i))

    def frame_path(self, i: int) -> str:
        return self._base.frame_path(self._index(i))

    def labels(self, kept: np.ndarray) -> TransitionLabels:
        return self._base.labels(np.asarray(kept, dtype=np.int64) + self._start)

    def tags(self) -> dict:
        return self._base.tags()

    def fingerprint_files(self) -> list:
        return self._base.fingerprint_files()

    def key_options(self) -> dict:
        # a part of a sequence is stored apart from the whole (its idempotency key differs)
        return {**self._base.key_options(), "scans": [int(self._start), int(self._stop)]}


def _read_through(name: str) -> property:
    return property(lambda self: getattr(self._base, name), doc=f"The whole sequence's ``{name}``.")


# What Sequence gives a default at class level (role, sensor, truth ...) is read from the base by
# name: the default would otherwise hide the reader's value (__getattr__ sees only what is found nowhere).
_SLICED = ("times", "frame_numbers", "areas")
for _name, _value in list(vars(Sequence).items()):
    plain = not (callable(_value) or isinstance(_value, (property, classmethod, staticmethod)))
    if plain and not _name.startswith("_") and _name not in _SLICED:
        setattr(SelectedSequence, _name, _read_through(_name))


class SelectedStream:
    """The items ``start .. stop-1`` of a streaming reader (one without ``len``), other attributes read through."""

    def __init__(self, base, jump: int, n_scans: int | None) -> None:
        self._base, self._jump, self._n_scans = base, int(jump), n_scans

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("_base", "_jump", "_n_scans"):
            raise AttributeError(name)
        return getattr(self._base, name)

    def __iter__(self):
        stop = None if self._n_scans is None else self._jump + self._n_scans
        return itertools.islice(iter(self._base), self._jump, stop)


def select_sequences(sequences, selection: Selection | None = None, *, where: str = "") -> list:
    """The sequences of ``sequences`` (what ``open_source`` returns) that ``selection`` keeps, each cut to its
    scans; the list as it is when the selection keeps everything.  SourceError for an unknown sequence
    (listing the names) or a jump past the end (naming the sequence and its length)."""
    sequences = list(sequences)
    if selection is None or selection.is_everything:
        return sequences
    names = [str(getattr(s, "name", k)) for k, s in enumerate(sequences)]
    kept = [sequences[k] for k in pick_sequences(names, selection.sequence, where=where)]
    if selection.n_scans is None and selection.jump == 0:
        return kept
    out = []
    for seq in kept:
        if not hasattr(seq, "__len__") and hasattr(seq, "__iter__"):
            out.append(SelectedStream(seq, selection.jump, selection.n_scans))
            continue
        label = f"{where}: sequence {seq.name}" if where else f"sequence {seq.name}"
        start, stop = scan_range(len(seq), n_scans=selection.n_scans, jump=selection.jump, where=label)
        out.append(SelectedSequence(seq, start, stop))
    return out
