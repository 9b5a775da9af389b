"""Histogram: le-inclusive buckets, cumulative JSON snapshots, and counts kept under concurrent observers."""

from __future__ import annotations

import json
import threading

import pytest

from distpatrol.metrics.histogram import SECONDS_BUCKETS, Histogram


def test_a_value_on_a_bound_falls_in_that_bound_and_the_rest_above_every_bound():
    histogram = Histogram([1.0, 2.0])
    for value in (0.5, 1.0, 1.5, 2.0, 2.5, 99.0):
        histogram.observe(value)
    assert histogram.snapshot() == {"le": [1.0, 2.0], "buckets": [2, 4], "count": 6, "sum": 106.5}


def test_an_empty_histogram_has_zero_buckets_and_its_snapshot_is_plain_json():
    snapshot = Histogram().snapshot()
    assert snapshot["le"] == list(SECONDS_BUCKETS) and snapshot["buckets"] == [0] * len(SECONDS_BUCKETS)
    assert json.loads(json.dumps(snapshot)) == snapshot


@pytest.mark.parametrize("bounds", [[], [2.0, 1.0], [1.0, 1.0], [1.0, float("inf")], [float("nan")]])
def test_bounds_must_be_finite_increasing_and_not_empty(bounds):
    with pytest.raises(ValueError, match="bounds"):
        Histogram(bounds)


def test_concurrent_observers_lose_no_count():
    histogram = Histogram([0.5])

    def observe():
        for i in range(2000):
            histogram.observe(i % 2)

    threads = [threading.Thread(target=observe) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert histogram.snapshot() == {"le": [0.5], "buckets": [4000], "count": 8000, "sum": 4000.0}
