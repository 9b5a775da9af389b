"""The soak's verdicts: a thread or file that comes and goes is no growth, a leak is."""

from __future__ import annotations

from distpatrol.chaos.soak import _growth


def test_a_count_that_flickers_by_one_does_not_grow_and_a_leak_does():
    assert _growth([34, 35, 34, 34, 35, 34, 35, 34, 34]) <= 0
    assert _growth([57, 57, 57, 58, 58, 59, 60, 61, 62]) > 0
    assert _growth([62]) == 0
