"""The collector's build settings: set and restored, a caller's frozen heap left frozen."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest

from quadanalysis.collector import BUILD_THRESHOLDS, tuned_for_build


@pytest.fixture
def unfrozen():
    """Each test starts from an unfrozen heap and the thresholds it found, and ends so."""
    thresholds = gc.get_threshold()
    was_frozen = gc.get_freeze_count()
    gc.unfreeze()
    yield
    gc.unfreeze()
    gc.set_threshold(*thresholds)
    if was_frozen:
        gc.freeze()


def test_inside_the_block_the_heap_is_frozen_and_collections_rarer(unfrozen):
    gc.set_threshold(700, 10, 10)
    with tuned_for_build():
        assert gc.get_threshold() == BUILD_THRESHOLDS
        assert gc.get_freeze_count() > 0
        # what the block allocates is not frozen: it is collected as usual
        before = gc.get_freeze_count()
        garbage = [[] for _ in range(1000)]
        assert gc.get_freeze_count() == before
        del garbage
    assert gc.get_threshold() == (700, 10, 10)
    assert gc.get_freeze_count() == 0


def test_the_previous_thresholds_come_back_after_an_exception(unfrozen):
    gc.set_threshold(500, 7, 3)
    with pytest.raises(RuntimeError), tuned_for_build():
        raise RuntimeError("a failed build")
    assert gc.get_threshold() == (500, 7, 3)
    assert gc.get_freeze_count() == 0


def test_a_heap_the_caller_froze_stays_frozen(unfrozen):
    gc.freeze()
    frozen = gc.get_freeze_count()
    with tuned_for_build():
        assert gc.get_freeze_count() >= frozen
    assert gc.get_freeze_count() >= frozen > 0


def test_the_build_thresholds_make_collections_rarer_than_the_default():
    default = (700, 10, 10)
    assert all(ours >= theirs for ours, theirs in zip(BUILD_THRESHOLDS, default, strict=True))
    assert BUILD_THRESHOLDS[0] > default[0]


def test_tune_for_build_is_for_the_rest_of_the_process():
    code = (
        "import gc; from quadanalysis.collector import tune_for_build, BUILD_THRESHOLDS\n"
        "tune_for_build()\n"
        "assert gc.get_threshold() == BUILD_THRESHOLDS, gc.get_threshold()\n"
        "assert gc.get_freeze_count() > 1000, gc.get_freeze_count()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
