"""Small I/O helpers: everything a user keeps is written to a temporary path and renamed."""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "AtomicFile",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "json_type",
    "npy_reason",
    "one_line",
    "save_figure",
]


def _temp_beside(target: Path, suffix: str | None) -> Path:
    """A new, empty temporary file next to ``target`` (same file system, so the rename is atomic)."""
    if target.is_dir():
        raise IsADirectoryError(f"{target}: is a folder; give a file name")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix or target.suffix)
    try:
        # mkstemp makes the file 0600 whatever the umask; a kept output is a file like any other,
        # readable by a colleague or a web server where the umask says so (0644 under umask 022).
        os.fchmod(fd, 0o666 & ~_current_umask())
    finally:
        os.close(fd)
    return Path(tmp)


_UMASK_LOCK = threading.Lock()


def _current_umask() -> int:
    """The process's umask: read from /proc where Linux has it (setting it, the only other way, would
    briefly give files other threads create at that moment a private mode), else set and restored."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    For writers that take a path (``np.save``, ``torch.save``, ``savefig``); :class:`AtomicFile`
    for a file written bit by bit.
    """
    target = Path(path)
    tmp_path = _temp_beside(target, suffix)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


class AtomicFile:
    """A binary file written under a temporary name and renamed onto ``path`` by :meth:`commit`.

    Until then ``path`` is untouched; :meth:`discard` (or leaving a ``with`` block by an
    exception) deletes the temporary file, so nothing half-written survives a failure.
    """

    def __init__(self, path: str | os.PathLike, *, fsync: bool = False) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self._tmp = _temp_beside(self.path, None)
        self.file = open(self._tmp, "wb")  # noqa: SIM115 - closed by commit() or discard()

    def write(self, data: bytes) -> int:
        return self.file.write(data)

    def commit(self) -> Path:
        if not self.file.closed:
            self.file.flush()
            if self.fsync:
                os.fsync(self.file.fileno())
            self.file.close()
            os.replace(self._tmp, self.path)
        return self.path

    def discard(self) -> None:
        if not self.file.closed:
            self.file.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename; return the path."""
    with AtomicFile(path, fsync=fsync) as fh:
        fh.write(data)
    return fh.path


def atomic_write_text(path: str | os.PathLike, text: str, *, fsync: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file and a rename; return the path."""
    return atomic_write_bytes(path, text.encode("utf-8"), fsync=fsync)


def save_figure(fig, path: str | os.PathLike, *, dpi: int = 150) -> Path:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt

    target = Path(path)
    with atomic_path(target) as tmp:
        fig.savefig(tmp, dpi=dpi, format=target.suffix.lstrip(".") or "png")
    plt.close(fig)
    return target


def npy_reason(exc: Exception) -> str:
    """Why an ``.npy`` did not load, without numpy's advice to allow pickles."""
    text = str(exc)
    if "allow_pickle" in text or "Object arrays" in text:
        return "it holds Python objects, not a plain numeric array"
    if "mmap length" in text or "cannot reshape" in text or "EOF" in text:
        return "the file is cut off"
    return (text.splitlines() or [type(exc).__name__])[0][:160]


def one_line(exc: Exception) -> str:
    """A one-line summary of an exception (a pydantic error: field and reason, not the whole dump)."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        try:
            return "; ".join(_pydantic_line(e) for e in errors()[:3])
        except Exception:  # not a pydantic error after all
            pass
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]


def _pydantic_line(error: dict) -> str:
    """``field: reason`` of one pydantic error, without pydantic's "Value error, " wording; a
    model-level check (no field) is its reason alone (it names its own flag or field)."""
    where = ".".join(str(p) for p in error["loc"])
    reason = str(error["msg"]).removeprefix("Value error, ")
    return f"{where}: {reason}" if where else reason


def json_type(value, *, article: bool = False) -> str:
    """The JSON name of a parsed value's type (what the user wrote, not Python's name for it):
    object, list, string, number, true, false or null; ``article``: "an object", "a list", ..."""
    if value is None or isinstance(value, bool):
        return {None: "null", True: "true", False: "false"}[value]
    names = {dict: "object", list: "list", str: "string", int: "number", float: "number"}
    name = names.get(type(value), type(value).__name__)
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}" if article and type(value) in names else name
