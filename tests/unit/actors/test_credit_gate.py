"""CreditGate: a worker's messages in flight against its share of the replay service's insert credits."""

from __future__ import annotations

import doctest
import threading
import time

import numpy as np

from distpatrol.actors import credit_gate
from distpatrol.actors.credit_gate import CreditGate
from distpatrol.transport.codec import Credits


def credits(share: int, *next_seq: int) -> Credits:
    return Credits(share=share, next_seq=np.array(next_seq, dtype=np.int64))


def test_docstrings():
    assert doctest.testmod(credit_gate).failed == 0


def test_only_ingested_messages_leave_the_flight_and_other_workers_entries_are_not_this_ones():
    gate = CreditGate(worker_id=1)
    for seq, valid in enumerate((0, 6, 6, 6)):
        gate.sent(seq, valid)
    gate.on_credits(credits(10, 4, 2))  # worker 0 is at 4; this worker's first two messages are in
    assert gate.in_flight == 12 and not gate.may_send()
    gate.on_credits(credits(13, 4, 2))
    assert gate.may_send()
    gate.on_credits(credits(1, 4, 4))
    assert gate.in_flight == 0 and gate.may_send()
    gate.on_credits(credits(0, 4, 4))
    assert not gate.may_send()  # no headroom: wait for samples


def test_an_earlier_run_under_the_same_id_is_not_taken_for_this_ones():
    gate = CreditGate(worker_id=0)
    gate.sent(0, 0)
    gate.sent(1, 8)
    gate.on_credits(credits(10, 5000))  # replay still counts the crashed run's messages
    assert gate.in_flight == 8
    gate.on_credits(credits(10, 1))  # it saw this run's first message
    assert gate.in_flight == 8
    gate.on_credits(credits(10, 2))
    assert gate.in_flight == 0


def test_a_worker_named_by_no_credits_counts_nothing_ingested():
    gate = CreditGate(worker_id=3)
    gate.sent(0, 4)
    gate.on_credits(credits(5, 9, 9))
    assert gate.in_flight == 4 and gate.may_send()


def test_wait_returns_when_credits_arrive_or_on_stop_and_counts_the_time():
    gate, stop = CreditGate(worker_id=0), threading.Event()
    threading.Timer(0.2, gate.on_credits, [credits(4, 0)]).start()
    began = time.monotonic()
    assert gate.wait(stop, poll_s=5.0)  # woken by the credits, not the poll
    assert 0.15 < time.monotonic() - began < 2.0 and gate.waited_s >= 0.15
    gate.sent(0, 4)
    threading.Timer(0.1, stop.set).start()
    assert not gate.wait(stop, poll_s=0.02)
