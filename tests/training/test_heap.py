"""training.heap: the set-up's objects frozen while learning, and given back after."""

import gc

import pytest

from training.heap import frozen_setup


class _Node:
    def __init__(self):
        self.me = self      # a cycle: only the cyclic collector frees it


@pytest.fixture
def unfrozen():
    if gc.get_freeze_count() or not gc.isenabled():
        pytest.skip("the process already froze objects or turned the collector off")
    yield
    gc.unfreeze()
    gc.enable()


def test_objects_before_are_frozen_inside_and_collected_again_after(unfrozen):
    before = _Node()
    with frozen_setup():
        assert gc.get_freeze_count() > 0
        assert not any(o is before for o in gc.get_objects())   # out of the generations
        made = _Node()
        assert any(o is made for o in gc.get_objects())         # new objects are tracked
    assert gc.get_freeze_count() == 0
    assert any(o is before for o in gc.get_objects())


def test_a_cycle_made_inside_is_still_collected(unfrozen):
    import weakref
    with frozen_setup():
        ref = weakref.ref(_Node())
        gc.collect()
        assert ref() is None


def test_garbage_before_is_collected_not_frozen(unfrozen):
    import weakref
    ref = weakref.ref(_Node())     # garbage already: a cycle nothing refers to
    with frozen_setup():
        assert ref() is None


def test_a_heap_frozen_by_the_caller_is_left_as_it_is(unfrozen):
    gc.freeze()
    count = gc.get_freeze_count()
    with frozen_setup():
        assert gc.get_freeze_count() == count
    assert gc.get_freeze_count() == count


def test_a_disabled_collector_is_left_alone(unfrozen):
    gc.disable()
    with frozen_setup():
        assert gc.get_freeze_count() == 0
    assert not gc.isenabled()


def test_unfrozen_after_an_error():
    if gc.get_freeze_count() or not gc.isenabled():
        pytest.skip("the process already froze objects or turned the collector off")
    with pytest.raises(RuntimeError):
        with frozen_setup():
            raise RuntimeError("learning failed")
    assert gc.get_freeze_count() == 0
