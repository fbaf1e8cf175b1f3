"""Python's cyclic garbage collector in the process that runs a campaign.

The collector runs whenever allocations outnumber deallocations by 700 (CPython's default) and
then looks through the young objects; every so often through all of them. A run allocates by
the thousand a generation (pymoo's Individuals and their dicts, the Evaluations, the report's
figures) and holds a great many long-lived objects (numpy, scipy, pymoo, matplotlib and their
modules): a full collection took 0.13-0.28 s of a serial run of 600 designs. While a run goes on,
the objects that exist as it starts are left out of every collection (gc.freeze: they live for
the whole run anyway), and a collection waits for 10,000 allocations. Both are undone when the
run ends, however it ends. Measured side by side (2026-12-24, bench_overhead's serial run of 120
x 5 generations, medians of 10): the optimisation 1 % faster, the whole run with its report
2.36 -> 2.17 s. Nothing a run computes depends on when garbage is collected.
"""
from __future__ import annotations

import contextlib
import gc
from typing import Iterator

YOUNG_THRESHOLD = 10_000


@contextlib.contextmanager
def collector_for_a_run() -> Iterator[None]:
    """The collector as a run wants it (the module's docstring), restored on the way out. A
    caller that froze objects itself keeps them frozen (gc.unfreeze would thaw them all), and
    one that turned collection off (a threshold of 0) keeps it off."""
    thresholds = gc.get_threshold()
    freezes = gc.get_freeze_count() == 0
    if freezes:
        gc.freeze()
    if thresholds[0] != 0:
        gc.set_threshold(max(YOUNG_THRESHOLD, thresholds[0]), *thresholds[1:])
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        if freezes:
            gc.unfreeze()
