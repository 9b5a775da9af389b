"""The learner's ring of VAE examples: newest kept, oldest pushed out and counted, distinct draws."""

from __future__ import annotations

import doctest

import numpy as np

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


def test_docstrings():
    assert doctest.testmod(vae_examples).failed == 0
