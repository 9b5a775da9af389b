"""The learner's ring of VAE examples: newest kept, oldest pushed out and counted, distinct draws."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from distpatrol.learner import vae_examples
from distpatrol.learner.vae_examples import ExampleBuffer


def _rows(first: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n examples whose sample maps are filled with their index."""
    values = np.arange(first, first + n, dtype=np.float32)[:, None, None] * np.ones((1, 2, 3), np.float32)
    return np.ones((n, 2, 3), bool), values, values / 10


def test_the_newest_examples_stay_and_the_pushed_out_ones_are_counted():
    buffer = ExampleBuffer(4, 2, 3)
    buffer.add(*_rows(0, 3))
    assert (len(buffer), buffer.received, buffer.dropped) == (3, 3, 0)
    buffer.add(*_rows(3, 3))
    assert (len(buffer), buffer.received, buffer.dropped) == (4, 6, 2)
    obs, truth = buffer.sample(4, np.random.default_rng(0))
    assert sorted(obs[:, 1, 0, 0].tolist()) == [2, 3, 4, 5]
    assert np.allclose(truth[:, 0, 0], obs[:, 1, 0, 0] / 10) and (obs[:, 0] == 1).all()


def test_draws_are_distinct_and_copies():
    buffer = ExampleBuffer(8, 2, 3)
    buffer.add(*_rows(0, 8))
    obs, _ = buffer.sample(5, np.random.default_rng(1))
    assert len(set(obs[:, 1, 0, 0].tolist())) == 5
    obs[:] = -1
    assert buffer.obs.min() >= 0


def test_a_restored_ring_holds_the_same_slots_and_places_the_next_example_alike():
    original, restored = ExampleBuffer(4, 2, 3), ExampleBuffer(4, 2, 3)
    original.add(*_rows(0, 6))  # wrapped: slot 2 is next
    restored.restore(*original.snapshot())
    assert (restored.received, restored.dropped) == (6, 2)
    for buffer in (original, restored):
        buffer.add(*_rows(6, 1))
    assert np.array_equal(restored.obs, original.obs) and np.array_equal(restored.truth, original.truth)
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert all(np.array_equal(a, b) for a, b in zip(original.sample(3, rng_a), restored.sample(3, rng_b), strict=True))


def test_a_ring_not_yet_full_saves_only_its_filled_slots_and_fits_a_larger_one():
    original = ExampleBuffer(4, 2, 3)
    original.add(*_rows(0, 3))
    arrays, received = original.snapshot()
    assert arrays["obs"].shape == (3, 2, 2, 3) and received == 3
    larger = ExampleBuffer(8, 2, 3)
    larger.restore(arrays, received)
    assert len(larger) == 3 and np.array_equal(larger.obs[:3], original.obs[:3])


@pytest.mark.parametrize("into, change, message", [
    ((2, 2, 3), {}, r"obs: \(4, 2, 2, 3\) float32, this ring of 2 takes \(2, 2, 2, 3\)"),  # a wrapped ring of another size
    ((4, 3, 3), {}, r"obs: \(4, 2, 2, 3\) float32, this ring of 4 takes \(4, 2, 3, 3\)"),  # another map
    ((4, 2, 3), {"truth": None}, "truth: missing"),
    ((4, 2, 3), {"truth": np.zeros((4, 2, 3))}, "truth: .* float64, this ring of 4 takes .* float32"),
])
def test_a_snapshot_that_does_not_fit_is_refused_and_the_ring_left_as_it_was(into, change, message):
    original = ExampleBuffer(4, 2, 3)
    original.add(*_rows(0, 6))
    arrays, received = original.snapshot()
    arrays = {k: v for k, v in {**arrays, **change}.items() if v is not None}
    target = ExampleBuffer(*into)
    with pytest.raises(ValueError, match=message):
        target.restore(arrays, received)
    assert target.received == 0 and not target.obs.any()


def test_docstrings():
    assert doctest.testmod(vae_examples).failed == 0
