"""A run leaves Python's garbage collector as it found it (execution/collector.py): the objects
that lived before the run frozen only while it goes on, the young generation's threshold raised
only then, whether the run ends, fails or is interrupted; and garbage made during the run is
still collected."""
from __future__ import annotations

import contextlib
import gc
import weakref

import pytest

from cosim_opt.execution.collector import YOUNG_THRESHOLD, collector_for_a_run


class Cycle:
    def __init__(self):
        self.me = self


@pytest.mark.parametrize("ending", [None, RuntimeError, KeyboardInterrupt])
def test_the_collector_is_restored_however_the_run_ends(ending):
    before, frozen = gc.get_threshold(), gc.get_freeze_count()
    with pytest.raises(ending) if ending else contextlib.nullcontext():
        with collector_for_a_run():
            assert gc.get_threshold()[0] == max(YOUNG_THRESHOLD, before[0])
            assert gc.get_freeze_count() > frozen
            if ending:
                raise ending()
    assert gc.get_threshold() == before and gc.get_freeze_count() == frozen


def test_garbage_made_during_a_run_is_collected():
    with collector_for_a_run():
        made = weakref.ref(Cycle())
        gc.collect()
        assert made() is None



def test_a_caller_that_froze_objects_or_turned_collection_off_keeps_it_so():
    before = gc.get_threshold()
    gc.freeze()
    frozen = gc.get_freeze_count()
    try:
        gc.set_threshold(0)
        with collector_for_a_run():
            assert gc.get_threshold()[0] == 0
        assert gc.get_freeze_count() == frozen and gc.get_threshold()[0] == 0
    finally:
        gc.set_threshold(*before)
        gc.unfreeze()
