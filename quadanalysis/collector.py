"""Python's cyclic garbage collector tuned for a report build.

A report build allocates millions of short-lived containers (matplotlib artists, transforms,
weasyprint boxes) on top of a large heap of imported modules (numpy, scipy, matplotlib,
python-control, numba, weasyprint). With the default thresholds (700, 10, 10) the collector
ran 1766 young, 161 middle and 12 full collections in one build, 3.2 s of its 34 s of CPU,
each full one walking every object of those modules again. Freezing the heap the imports
built (:func:`gc.freeze`) takes it out of every later collection, and larger thresholds make
the collections rarer; the same build then spent 0.6 s in 57 young and 2 middle collections.
Nothing the build computes depends on when garbage is collected.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["BUILD_THRESHOLDS", "tune_for_build", "tuned_for_build"]

#: Young, middle and old generation thresholds during a build (Python's default: 700, 10, 10).
#: A young collection every 20 000 net allocations rather than 700; full collections rare, so
#: the cyclic garbage of the figures already rendered (a few MB each) waits longer to be freed.
BUILD_THRESHOLDS: tuple[int, int, int] = (20_000, 20, 100)


def tune_for_build() -> None:
    """Freeze the objects alive now and set :data:`BUILD_THRESHOLDS`, for the rest of the
    process (a worker of the report, forked from a server that has imported what it runs)."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(*BUILD_THRESHOLDS)


@contextmanager
def tuned_for_build() -> Iterator[None]:
    """:data:`BUILD_THRESHOLDS` and the heap alive now frozen while the block runs; the
    previous thresholds and an unfrozen heap after it (a library caller's process is left as
    it was; a heap it had frozen stays frozen)."""
    previous = gc.get_threshold()
    freezing = gc.get_freeze_count() == 0  # a heap the caller froze stays frozen
    if freezing:
        gc.freeze()
    gc.set_threshold(*BUILD_THRESHOLDS)
    try:
        yield
    finally:
        gc.set_threshold(*previous)
        if freezing:
            gc.unfreeze()
