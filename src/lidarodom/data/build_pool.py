"""Data images of chunks of frames, computed in a pool (threads or spawned processes) or inline.

:func:`lidarodom.data.build.build_store` cuts each sequence into chunks of
``CHUNK_FRAMES`` frames and consumes the chunks in submission order, a bounded number in
flight, so memory stays flat.  An unreadable scan is skipped and counted (``strict``: an
error naming file and frame); a scan with no finite point left is skipped as ``empty scan``.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from lidarodom.image import ImageSpec, make_image
from lidarodom.sources.base import Sequence, SourceError, clean_points

__all__ = ["CHUNK_FRAMES", "Chunk", "chunks_of", "make_executor", "ordered", "tasks_of"]

CHUNK_FRAMES = 32


@dataclass
class Chunk:
    """The images of the kept frames of one chunk, and what was skipped and why."""

    images: np.ndarray  # (k, H, W) float32 of the kept frames
    kept: np.ndarray  # indices into the sequence
    skipped: Counter
    nonfinite: int
    warnings: list[str]


def _image_of(seq: Sequence, i: int, spec: ImageSpec, strict: bool, chunk: Chunk) -> np.ndarray | None:
    where = seq.describe(i)
    try:
        raw = seq.read_points(i)
        points, n_bad = clean_points(raw, where=where)
    except (ValueError, OSError) as exc:
        if strict:
            raise SourceError(f"{where}: {exc}") from exc
        chunk.skipped["unreadable scan"] += 1
        chunk.warnings.append(f"{where}: skipped, {exc}")
        return None
    chunk.nonfinite += n_bad
    if points.shape[0] == 0:
        chunk.skipped["empty scan"] += 1
        chunk.warnings.append(f"{where}: skipped, empty scan")
        return None
    return make_image(points, spec=spec)


def _chunk_images(seq: Sequence, start: int, stop: int, spec: ImageSpec, strict: bool) -> Chunk:
    chunk = Chunk(np.zeros((0, *spec.shape), np.float32), np.zeros(0, np.int64), Counter(), 0, [])
    images, kept = [], []
    for i in range(start, stop):
        img = _image_of(seq, i, spec, strict, chunk)
        if img is not None:
            images.append(img)
            kept.append(i)
    if images:
        chunk.images, chunk.kept = np.stack(images), np.array(kept, dtype=np.int64)
    return chunk


_WORKER: dict = {}


def _init_worker(sequences: list[Sequence], spec: ImageSpec, strict: bool) -> None:
    _WORKER.update(sequences=sequences, spec=spec, strict=strict)


def _worker_chunk(k: int, start: int, stop: int) -> Chunk:
    return _chunk_images(_WORKER["sequences"][k], start, stop, _WORKER["spec"], _WORKER["strict"])


class _InlineExecutor(Executor):
    """Runs tasks when submitted: one worker, no processes (tests, tiny builds)."""

    def submit(self, fn, *args, **kwargs) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # re-raised by result(), as a pool would
            fut.set_exception(exc)
        return fut


def ordered(executor: Executor, fn: Callable, tasks: Iterable[tuple], window: int) -> Iterator[tuple[tuple, Chunk]]:
    pending: deque[tuple[tuple, Future]] = deque()
    for task in tasks:
        pending.append((task, executor.submit(fn, *task)))
        if len(pending) >= window:
            t, fut = pending.popleft()
            yield t, fut.result()
    while pending:
        t, fut = pending.popleft()
        yield t, fut.result()


def tasks_of(sequences: list[Sequence], todo: list[int]) -> list[tuple[int, int, int]]:
    """The tasks (sequence index, first frame, stop) of the sequences ``todo``, in order."""
    return [
        (k, a, min(a + chunk_size(sequences[k]), len(sequences[k])))
        for k in todo
        for a in range(0, len(sequences[k]), chunk_size(sequences[k]))
    ]


def chunk_size(seq: Sequence) -> int:
    # A stream that decodes sequentially (pcap) is one task: restarting it per chunk is quadratic.
    return max(len(seq), 1) if seq.sequential else CHUNK_FRAMES


def chunks_of(stream: Iterator, k: int, seq: Sequence, on_progress) -> Iterator[Chunk]:
    n_chunks = -(-len(seq) // chunk_size(seq))
    for _ in range(n_chunks):
        (kk, _, stop), chunk = next(stream)
        assert kk == k, "chunks arrive in submission order"
        if on_progress:
            on_progress(seq.name, stop, len(seq))
        yield chunk


def make_executor(
    kind: str, sequences: list[Sequence], spec: ImageSpec, strict: bool, workers: int
) -> tuple[Executor, Callable[[int, int, int], Chunk]]:
    """The pool and the task function (sequence index, start, stop) -> chunk."""
    if kind not in ("process", "thread"):
        raise ValueError(f"--executor {kind}: unknown; use process or thread")
    local = functools.partial(_indexed_chunk, sequences, spec, strict)
    if workers <= 1:
        return _InlineExecutor(), local
    if kind == "thread":
        return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="lidarodom-build"), local
    # spawn, not fork: the parent may hold torch/numba threads, which fork does not copy safely.
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(sequences, spec, strict),
    )
    return pool, _worker_chunk


def _indexed_chunk(sequences: list[Sequence], spec: ImageSpec, strict: bool, k: int, start: int, stop: int) -> Chunk:
    return _chunk_images(sequences[k], start, stop, spec, strict)
