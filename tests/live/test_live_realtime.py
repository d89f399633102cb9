"""lidarodom.live.realtime: the frozen collector still collects new garbage; priority and affinity are restored."""

from __future__ import annotations

import gc
import os
import weakref

import pytest

from lidarodom.live.realtime import (
    freeze_gc,
    pin_to_core,
    realtime_priority,
    set_realtime_priority,
)


class _Node:
    pass


@pytest.fixture
def unfreeze_after():
    yield
    gc.unfreeze()  # back into the oldest generation: later tests see an ordinary collector


def test_freeze_gc_exempts_what_is_alive_and_still_collects_new_cycles(unfreeze_after):
    old = _Node()
    old.self = old
    old_ref = weakref.ref(old)
    frozen = freeze_gc()
    assert frozen == gc.get_freeze_count() > 1000  # the interpreter, pytest, numpy: thousands of objects
    del old
    gc.collect()
    assert old_ref() is not None, "a frozen cycle is never collected"
    new = _Node()
    new.self = new
    new_ref = weakref.ref(new)
    del new
    gc.collect()
    assert new_ref() is None, "garbage made after the freeze is collected as usual"
    assert gc.isenabled()


def test_pin_to_core_rejects_a_cpu_it_may_not_use_and_pins_to_one():
    allowed = os.sched_getaffinity(0)
    with pytest.raises(ValueError, match="not available"):
        pin_to_core(max(allowed) + 1000)
    try:
        chosen = pin_to_core(None)
        assert chosen == max(allowed) and os.sched_getaffinity(0) == {chosen}
    finally:
        os.sched_setaffinity(0, allowed)


def test_realtime_priority_is_restored_after_the_block_even_on_an_error():
    before = os.sched_getscheduler(0)
    with realtime_priority(None):
        assert os.sched_getscheduler(0) == before
    try:
        with pytest.raises(RuntimeError, match="inside"), realtime_priority(5):
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 5
            raise RuntimeError("inside")
    except PermissionError:
        pytest.skip("this process may not use SCHED_FIFO")
    assert os.sched_getscheduler(0) == before


@pytest.mark.parametrize("priority", [0, 100])
def test_realtime_priority_out_of_range_is_an_error(priority):
    with pytest.raises(ValueError, match="1..99"):
        set_realtime_priority(priority)
