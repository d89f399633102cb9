"""The files of a stored sequence: what each ``.npy`` must hold, checked from its header and size.

Reading a header costs one small read, so :class:`lidarodom.data.store.Store` checks every
file of every sequence when it opens: a file cut off, of another shape or dtype than
``store.json`` and the spec say, is refused there, naming the file, before a reader (``info``,
``train``, ``merge``) writes anything or numpy fails deep inside a batch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lidarodom.io_utils import npy_reason

__all__ = ["ARRAYS", "IMAGE_DTYPES", "npy_problem"]

IMAGE_DTYPES = ("float16", "float32", "uint8")

# array -> (shape after the frame axis, dtype kinds it may have); images: the store's spec and dtype
ARRAYS = {"images": ((), ""), "times": ((), "f"), "frames": ((), "iu"), "labels": ((2,), "f"), "areas": ((), "U")}


def npy_problem(path: Path, shape: tuple[int, ...], kinds: str) -> str | None:
    """What is wrong with one ``.npy`` file against the shape and dtype it must have (header and size only).

    ``kinds``: numpy dtype kind letters (``"f"``), or a dtype name (``"float16"``) that must match exactly.
    """
    try:
        with open(path, "rb") as fh:
            major, _minor = np.lib.format.read_magic(fh)
            read = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            found, _fortran, dtype = read(fh)
            offset = fh.tell()
    except FileNotFoundError:
        return f"{path}: missing"
    except (OSError, ValueError) as exc:
        return f"{path}: unreadable ({npy_reason(exc)})"
    if dtype.hasobject:
        return f"{path}: it holds Python objects, not a plain numeric array"
    if tuple(found) != shape:
        return f"{path}: an array of shape {tuple(found)}, expected {shape} (store.json's frames and image spec)"
    if (dtype.name != kinds) if kinds in IMAGE_DTYPES else (dtype.kind not in kinds):
        wanted = kinds if kinds in IMAGE_DTYPES else {"f": "floats", "iu": "integers", "U": "text"}[kinds]
        return f"{path}: {dtype.name} values, expected {wanted}"
    need = offset + int(np.prod(found, dtype=np.int64)) * dtype.itemsize
    size = path.stat().st_size
    if size < need:
        return f"{path}: the file is cut off ({size:,} bytes, {need:,} expected)"
    return None
