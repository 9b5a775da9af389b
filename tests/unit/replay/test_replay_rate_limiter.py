"""Rate limiting of inserts against samples, and the config check that rejects deadlocks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from distpatrol.config.errors import ConfigError
from distpatrol.config.schema import ReplayConfig
from distpatrol.replay import RateLimiter, ReplayBuffer, check_rate_limits
from distpatrol.types import StepBatch, StepState


def test_min_size_holds_samples_back():
    limiter = RateLimiter(min_size=10)
    limiter.insert(9)
    assert not limiter.can_sample(1) and limiter.can_insert(100)
    limiter.insert(1)
    assert limiter.can_sample(1_000_000)  # no ratio: any batch, any time


def test_ratio_makes_the_leading_side_wait():
    limiter = RateLimiter(min_size=4, samples_per_insert=2.0, error_buffer=8.0)
    limiter.insert(4)  # deviation 0
    assert limiter.can_insert(4) and not limiter.can_insert(5)  # +8 allowed, +10 not
    assert limiter.can_sample(8) and not limiter.can_sample(9)
    limiter.sample(8)  # deviation -8: samples must wait for inserts
    assert not limiter.can_sample(1) and limiter.can_insert(8)
    limiter.insert(8)  # deviation +8
    assert limiter.can_sample(16) and not limiter.can_insert(1)


def test_inserts_never_wait_before_min_size():
    limiter = RateLimiter(min_size=100, samples_per_insert=1.0, error_buffer=1.0)
    limiter.insert(99)
    assert limiter.can_insert(64)  # overshoots min_size by more than the buffer, still allowed


@settings(max_examples=200, deadline=None)
@given(
    spi=st.floats(0.05, 20.0), batch=st.integers(1, 256), step=st.integers(1, 256),
    slack=st.floats(0.0, 3.0), min_size=st.integers(1, 2000), seed=st.integers(0, 2**16),
)
def test_accepted_configs_never_deadlock(spi, batch, step, slack, min_size, seed):
    """If check_rate_limits accepts a config, acting or learning can always move on."""
    error_buffer = (batch + step * spi) / 2 * (1 + slack)
    config = ReplayConfig(capacity=10**6, min_size=min_size, samples_per_insert=spi, error_buffer=error_buffer)
    check_rate_limits(config, batch_size=batch, inserts_per_step=step)
    limiter = RateLimiter(min_size=min_size, samples_per_insert=spi, error_buffer=error_buffer)
    rng = np.random.default_rng(seed)
    for _ in range(300):
        n = int(rng.integers(1, step + 1))  # an insert step brings up to `step` transitions
        can_insert, can_sample = limiter.can_insert(n), limiter.can_sample(batch)
        assert can_insert or can_sample
        if limiter.inserted >= min_size and abs(n - limiter.headroom()) > 1e-6:  # the credits say what can_insert says
            assert can_insert == (n < limiter.headroom())
        if can_insert and (not can_sample or rng.random() < 0.5):
            limiter.insert(n)
        else:
            limiter.sample(batch)


def test_check_rejects_min_size_beyond_capacity():
    with pytest.raises(ConfigError) as err:
        check_rate_limits(ReplayConfig(capacity=100, min_size=101), batch_size=64, inserts_per_step=64)
    assert err.value.key == "replay.min_size"


def test_check_rejects_an_error_buffer_too_small_for_one_step_and_one_batch():
    config = ReplayConfig(samples_per_insert=4.0, error_buffer=100.0)
    with pytest.raises(ConfigError) as err:
        check_rate_limits(config, batch_size=64, inserts_per_step=64)  # needs (64 + 256) / 2 = 160
    assert err.value.key == "replay.error_buffer" and "160" in err.value.message
    check_rate_limits(dataclasses.replace(config, error_buffer=160.0), batch_size=64, inserts_per_step=64)
    check_rate_limits(ReplayConfig(), batch_size=64, inserts_per_step=64)  # defaults pass


def test_buffer_sample_returns_none_until_allowed():
    config = ReplayConfig(capacity=100, min_size=6, samples_per_insert=1.0, error_buffer=4.0)
    rb = ReplayBuffer(config, n_agents=2, height=3, width=3, trail_length=2, gamma=0.9)

    def batch(seq, first=False):
        state = StepState(
            np.zeros((1, 3, 3), np.uint8), np.zeros((1, 3, 3), np.uint8), np.zeros((1, 2, 2), np.int16),
            np.ones((1, 2), bool), np.zeros((1, 2, 2, 2), np.int16),
        )
        z = np.zeros((1, 2))
        return StepBatch(0, seq, 0, np.zeros(1, int), np.array([first]), state, z.astype(np.int8),
                         z.astype(np.float32), z.astype(bool), np.full((1, 2), not first))

    rb.add(batch(0, first=True))
    for seq in (1, 2):
        rb.add(batch(seq))
    assert rb.sample(1, 0.4) is None  # 4 < min_size
    rb.add(batch(3))
    assert rb.sample(4, 0.4) is not None  # deviation 0 -> -4
    assert rb.sample(1, 0.4) is None  # the ratio says wait for inserts
    assert rb.limiter.headroom() == 8 and rb.limiter.can_insert(8) and not rb.limiter.can_insert(9)


def test_inserts_made_while_excusing_are_left_out_of_the_ratio():
    limiter = RateLimiter(min_size=4, samples_per_insert=1.0, error_buffer=8.0)
    limiter.insert(12)  # deviation +8: inserts wait
    assert not limiter.can_insert(1) and limiter.headroom() == 0
    limiter.excusing = True  # the learner is gone
    assert limiter.can_insert(10**6) and limiter.headroom() == float("inf")
    limiter.insert(1000)
    limiter.excusing = False  # it samples again: as if the 1000 never came
    assert limiter.excused == 1000 and limiter.headroom() == 0 and not limiter.can_insert(1)
    assert limiter.can_sample(16) and not limiter.can_sample(17)
    limiter.sample(16)
    assert limiter.headroom() == 16
