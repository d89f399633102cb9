"""Process settings for a steady per-scan latency: a frozen garbage collector, real-time priority, one core.

Why each helps (the measurements are in docs/realtime.md and BENCHMARKS.md,
``benchmarks/bench_latency.py``):

* The tail of the per-scan latency is other processes' time slices: the network's
  own CPU time varies little, while on a loaded core many scans of a pinned process
  are preempted at least once.  ``SCHED_FIFO`` (:func:`set_realtime_priority`)
  removes that.
* Python's cyclic garbage collector: with torch, ONNX Runtime and the decoder loaded
  a process tracks a few hundred thousand objects, and a collection lands on
  whichever scan is running.  :func:`freeze_gc` after the warm-up moves everything
  allocated so far out of the collector's reach (``gc.freeze``): collections in the
  steady state then only see the few objects of the last scans.

None of this changes a number the pipeline computes.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
from collections.abc import Iterator

__all__ = ["freeze_gc", "normal_priority", "pin_to_core", "realtime_priority", "set_realtime_priority"]

log = logging.getLogger(__name__)


def freeze_gc() -> int:
    """Collect once, then exempt every object alive now from later collections; how many are frozen.

    Call it after the models are loaded and warmed up, right before the steady loop.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def pin_to_core(core: int | None = None) -> int:
    """Restrict this process to one CPU (default: the last one it may use); the CPU chosen."""
    allowed = sorted(os.sched_getaffinity(0))
    chosen = allowed[-1] if core is None else int(core)
    if chosen not in allowed:
        raise ValueError(f"CPU {chosen} is not available to this process (allowed: {allowed})")
    os.sched_setaffinity(0, {chosen})
    return chosen


def set_realtime_priority(priority: int) -> None:
    """Run the calling thread (and threads it starts later) under ``SCHED_FIFO`` at ``priority`` (1-99).

    A FIFO thread is never preempted by ordinary processes; keep its duty cycle low
    (the live loop sleeps between scans), since it can starve them.  Raises
    PermissionError with a hint when the process may not (needs CAP_SYS_NICE or an
    ``rtprio`` limit, e.g. ``ulimit -r 50``).
    """
    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not low <= int(priority) <= high:
        raise ValueError(f"real-time priority must be in {low}..{high}, got {priority}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except PermissionError:
        raise PermissionError(
            f"not allowed to use real-time priority {priority} (SCHED_FIFO): run as root, "
            "with CAP_SYS_NICE, or raise the rtprio limit (ulimit -r)"
        ) from None


def normal_priority() -> None:
    """Back to the ordinary time-sharing scheduler (``SCHED_OTHER``)."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


@contextlib.contextmanager
def realtime_priority(priority: int | None) -> Iterator[None]:
    """``SCHED_FIFO`` at ``priority`` inside the block (None: leave the scheduler alone); restored after."""
    if priority is None:
        yield
        return
    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    set_realtime_priority(priority)
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], os.sched_param(before[1]))
