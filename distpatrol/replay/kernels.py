"""Compiled kernels of the replay write path: ring claims and ReplayBuffer.add's stream and record work in one pass."""

from __future__ import annotations

import numba
import numpy as np

#: add_batch status: stored.
STORED = 0
#: add_batch status: a lake of the batch has no stream yet; nothing changed (make its stream, then call again).
UNSEEN_LAKE = 1
#: add_batch status: the batch would store more states than the state ring holds; nothing changed.
TOO_MANY_STATES = 2

#: A completed agent-transition on its way into the records, with the generations of the states it names.
DONE = np.dtype(
    [
        ("state", np.int64),
        ("state_generation", np.int64),
        ("next_state", np.int64),
        ("next_generation", np.int64),
        ("agent", np.int64),
        ("action", np.int64),
        ("reward", np.float32),
        ("discount", np.float32),
        ("version", np.int64),
    ],
    align=True,
)


@numba.njit(cache=True, nogil=True)
def claim(generation, cursor, n):  # pragma: no cover - compiled
    """The `n` ring slots from `cursor` on (repeating past the end); each hand-out bumps its slot's generation."""
    slots = np.empty(n, np.int64)
    for i in range(n):
        slot = (cursor + i) % len(generation)
        generation[slot] += 1
        slots[i] = slot
    return slots


@numba.njit(cache=True, nogil=True)
def add_batch(
    batch, table, broken, streams, pending, powers, ring, ring_cursor, outgoing, records, live, generation, cursor
):  # pragma: no cover - compiled
    """Store one StepBatch: NStepStreams' n-step bookkeeping and Storage's record writes, in the old vectorized order.

    In turn: resolve the lakes' streams; pick the rows that store a state (unlinked, moved, or with
    an active agent); on a sequence gap flush every pending transition of the worker's streams
    (`broken`) and unlink them; flush the pending transitions of agents with no transition here;
    claim the rows' state slots, invalidating the live transitions that start at a recycled slot;
    add the step's rewards to the pending transitions and complete the finished ones; complete
    or start the new transitions and make the new states the streams' last; write the completed
    transitions whose states are still stored into the next transition slots, oldest first (of
    more than the capacity, the oldest are dropped). Completions keep the order of the flushes,
    then the pending ones, then the new ones.

    Args:
        batch: (lakes int64, first, valid, active, rewards, terminated, actions, version) of the StepBatch.
        table: the worker's lake -> stream table; broken: its streams when its sequence broke, else empty.
        streams, pending, powers: NStepStreams.arrays, its pending count and gamma ** (0..n).
        ring, ring_cursor: the state writer's generations and cursor; outgoing: Storage.outgoing.
        records, live, generation, cursor: the transition records, live flags, writer generations and cursor.

    Returns:
        (status, pending, rows, orphans, slots, overflow, evicted): the new pending count, the batch
        rows whose states go to the ring slots from ring_cursor on, the invalidated transitions (a
        transition found twice is listed twice), the transition slots written, the completed
        transitions dropped for capacity and the live ones overwritten.
    """
    lakes, first, valid, active, rewards, terminated, actions, version = batch
    last_slot = streams[0]
    none = np.empty(0, np.int64)
    n_lakes, n_agents = valid.shape
    ids = np.empty(n_lakes, np.int64)
    for i in range(n_lakes):
        if lakes[i] >= len(table) or table[lakes[i]] < 0:
            return UNSEEN_LAKE, pending, none, none, none, 0, 0
        ids[i] = table[lakes[i]]
    gap = len(broken) > 0
    moving = np.zeros((n_lakes, n_agents), np.bool_)
    """The agent transitions that exist and link to the stream's last state."""
    rows = np.empty(n_lakes, np.int64)
    n_rows = np.int64(0)  # int64s, not literal 0s, which would compile the callees twice
    for i in range(n_lakes):
        linked = not (gap or first[i]) and last_slot[ids[i]] >= 0
        if linked:
            moving[i] = valid[i]
        # a finished lake waiting for its reset (no transition in, no active agent) adds nothing to store
        if not linked or moving[i].any() or active[i].any():
            rows[n_rows] = i
            n_rows += 1
    rows = rows[:n_rows]
    if n_rows > len(ring):
        return TOO_MANY_STATES, pending, rows, none, none, 0, 0
    done = np.empty(pending + n_lakes * n_agents, DONE)
    m = np.int64(0)
    nobody = np.zeros(n_agents, np.bool_)
    for s in broken:  # a gap: every pending transition of the worker completes, its streams unlink
        m = _flush(done, m, streams, s, nobody, powers)
        last_slot[s] = -1
    for i in range(n_lakes):
        m = _flush(done, m, streams, ids[i], moving[i], powers)
    slots = claim(ring, ring_cursor, n_rows)
    orphans = _orphans(slots, outgoing, records, live, generation)
    for r, i in enumerate(rows):
        for a in range(n_agents):
            if moving[i, a]:
                m = _collect(
                    done, m, streams, ids[i], a, rewards[i, a], terminated[i, a], slots[r], ring[slots[r]], powers
                )
    pending -= m  # so far every completion emptied a pending entry
    for r, i in enumerate(rows):
        pending, m = _step(
            done, m, streams, ids[i], moving[i], actions[i], rewards[i], terminated[i], version, slots[r],
            ring[slots[r]], pending, powers,
        )
    written, overflow, evicted = _insert(done[:m], ring, outgoing, records, live, generation, cursor)
    return STORED, pending, rows, orphans, written, overflow, evicted


@numba.njit(cache=True, nogil=True)
def _complete(done, m, streams, s, a, j, next_slot, next_generation, discount):  # pragma: no cover - compiled
    """Empty pending entry (s, a, j) into done[m], as a transition ending at `next_slot`; returns m + 1."""
    k, slot, generation, action, version, reward = streams[3:]
    k[s, a, j] = 0
    d = done[m]
    d.state, d.state_generation = slot[s, a, j], generation[s, a, j]
    d.next_state, d.next_generation = next_slot, next_generation
    d.agent, d.action, d.reward, d.version = a, action[s, a, j], reward[s, a, j], version[s, a, j]
    d.discount = discount
    return m + 1


@numba.njit(cache=True, nogil=True)
def _flush(done, m, streams, s, stay, powers):  # pragma: no cover - compiled
    """Complete the pending transitions of stream s's agents but `stay` from its last state, with gamma ** k."""
    last_slot, last_generation, k = streams[0], streams[1], streams[3]
    for a in range(k.shape[1]):
        for j in range(k.shape[2]):
            if k[s, a, j] and not stay[a]:
                m = _complete(done, m, streams, s, a, j, last_slot[s], last_generation[s], powers[k[s, a, j]])
    return m


@numba.njit(cache=True, nogil=True)
def _collect(done, m, streams, s, a, reward, terminated, next_slot, next_generation, powers):  # pragma: no cover
    """Add gamma ** k `reward` to agent (s, a)'s pending transitions; complete those at n steps or terminated."""
    k, rewards = streams[3], streams[8]
    n = k.shape[2]
    for j in range(n):
        if k[s, a, j]:
            rewards[s, a, j] += powers[k[s, a, j]] * np.float64(reward)
            k[s, a, j] += 1
            if k[s, a, j] == n or terminated:
                discount = 0.0 if terminated else powers[k[s, a, j]]
                m = _complete(done, m, streams, s, a, j, next_slot, next_generation, discount)
    return m


@numba.njit(cache=True, nogil=True)
def _step(
    done, m, streams, s, moving, actions, rewards, terminated, batch_version, next_slot, next_generation,
    pending, powers,
):  # pragma: no cover - compiled
    """Take the new transitions of stream s (one batch row) into `done` or pending; its new state becomes its last.

    A transition completes at once when its agent terminated (discount 0) or when n = 1 (gamma);
    otherwise it waits in entry steps[s] % n. Returns (pending, m).
    """
    last_slot, last_generation, steps, k, slot, generation, action, version, reward = streams
    n = k.shape[2]
    if moving.any():
        j = steps[s] % n
        for a in range(len(moving)):
            if not moving[a]:
                continue
            if terminated[a] or n == 1:
                d = done[m]
                d.state, d.state_generation = last_slot[s], last_generation[s]
                d.next_state, d.next_generation = next_slot, next_generation
                d.agent, d.action, d.reward, d.version = a, actions[a], rewards[a], batch_version
                d.discount = 0.0 if terminated[a] else powers[1]
                m += 1
            else:
                k[s, a, j] = 1
                reward[s, a, j] = rewards[a]
                slot[s, a, j], generation[s, a, j] = last_slot[s], last_generation[s]
                action[s, a, j], version[s, a, j] = actions[a], batch_version
                pending += 1
        steps[s] += 1
    last_slot[s], last_generation[s] = next_slot, next_generation
    return pending, m


@numba.njit(cache=True, nogil=True)
def _orphans(slots, outgoing, records, live, generation):  # pragma: no cover - compiled
    """Invalidate the live transitions that start at the recycled state `slots` and clear their outgoing rows.

    An outgoing entry goes stale when its transition slot is rewritten; the start-slot check drops
    those. Returns the transitions found (all of them before invalidating any, as a vectorized
    check would; one found twice is invalidated once).
    """
    found = np.empty(outgoing.shape[1] * len(slots), np.int64)
    n = 0
    for slot in slots:
        for t in outgoing[slot]:
            if t >= 0 and live[t] and records[t].ends[0] == slot:
                found[n] = t
                n += 1
        outgoing[slot] = -1
    for t in found[:n]:
        if live[t]:
            live[t] = False
            generation[t] += 1
    return found[:n]


@numba.njit(cache=True, nogil=True)
def _insert(done, ring, outgoing, records, live, generation, cursor):  # pragma: no cover - compiled
    """Write the transitions of `done` whose two states still hold (oldest first, at most the capacity).

    Returns:
        (slots, overflow, evicted): the transition slots written, the alive transitions dropped
        for capacity (the oldest), and how many of the slots held a live transition.
    """
    keep = np.empty(len(done), np.int64)
    kept = 0
    for e in range(len(done)):
        d = done[e]
        if ring[d.state] == d.state_generation and ring[d.next_state] == d.next_generation:
            keep[kept] = e
            kept += 1
    overflow = max(0, kept - len(records))
    slots = claim(generation, cursor, kept - overflow)
    evicted = 0
    for i in range(len(slots)):
        t, d = slots[i], done[keep[overflow + i]]
        evicted += live[t]
        record = records[t]
        record.ends[0], record.ends[1] = d.state, d.next_state
        record.agent, record.action, record.version = d.agent, d.action, d.version
        record.reward, record.discount = d.reward, d.discount
        live[t] = True
        outgoing[d.state, d.agent] = t
    return slots, overflow, evicted
