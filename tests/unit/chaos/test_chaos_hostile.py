"""The hostile-input scenario (short): every hostile message refused and counted, none stored, no crash."""

from __future__ import annotations

import json

from distpatrol.chaos.hostile import KINDS, chaos_hostile
from distpatrol.cli import main


def test_every_hostile_kind_is_refused_counted_and_kept_out_of_the_buffer():
    result = chaos_hostile(hostile=20 * len(KINDS), valid=1200, lakes=4, capacity=2_000)
    assert result["all_rejected_and_counted"] and result["rejected"] == 20 * len(KINDS)
    assert result["crashes"] == 0 and result["only_valid_items_in_buffer"]
    # every agent of every lake of the mixed phase's 1200 messages (3 turns), less its episode starts (1 in 150)
    assert 1200 * 4 * 4 - 9 * 4 * 4 <= result["valid_inserted"] == result["valid_expected"] < 1200 * 4 * 4
    assert set(result["hostile_by_kind"]) == set(KINDS)
    assert sum(result["dropped_by_reason"].values()) == result["rejected"]  # the empty messages' phase counts apart
    assert 0 < result["floor_rate_ratio"] and 0 < result["valid_rate_ratio"] and 0 < result["probe_rate_ratio"]
    assert set(result["refusal_us_by_kind"]) == set(KINDS) and min(result["refusal_us_by_kind"].values()) > 0
    # each kind lands on the reason that names it
    assert {"malformed", "oversized", "shape", "non_finite", "version", "duplicate", "worker", "value"} <= set(
        result["dropped_by_reason"]
    )


def test_the_cli_prints_one_json_object_and_succeeds(capsys):
    assert main(["chaos", "hostile", "--hostile", "170", "--valid", "200", "--lakes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["bench"] == "chaos_hostile" and result["rejected"] == 170


def test_each_kind_is_refused_for_its_own_reason():
    import itertools

    import numpy as np

    from distpatrol.chaos.hostile import _Forger, _random_state, _stream
    from distpatrol.config.schema import ReplayConfig
    from distpatrol.replay.buffer import ReplayBuffer
    from distpatrol.replay.service import ReplayService
    from distpatrol.transport.codec import Codec, Limits
    from distpatrol.transport.keys import Keys

    expected = {
        "random_bytes": "malformed", "truncated": "malformed", "oversized": "oversized", "deep_nesting": "malformed",
        "huge_length": "malformed", "wrong_dtype": "malformed", "wrong_shape": "shape", "nan_reward": "non_finite",
        "inf_reward": "non_finite", "bad_version": "version", "replayed_seq": "duplicate", "other_worker": "worker",
        "priorities_random": "malformed", "priorities_nan": "non_finite", "priorities_negative": "value",
        "priorities_wrong_dtype": "malformed", "priorities_too_many": "shape",
    }
    assert set(expected) == set(KINDS)
    limits = Limits(n_agents=2, height=9, width=11, trail_length=3, max_message_bytes=1 << 20)
    codec, keys, rng = Codec(limits), Keys("chaos"), np.random.default_rng(1)
    forger = _Forger(codec, rng, 3, 2, limits)
    for kind, reason in expected.items():
        buffer = ReplayBuffer(ReplayConfig(capacity=100, min_size=1), n_agents=2, height=9, width=11, trail_length=3, gamma=0.9)
        service = ReplayService(buffer, codec, keys)
        pool = [_random_state(rng, 3, 2, 9, 11, 3)]
        for batch in itertools.islice(_stream(pool, rng, 2), 10):  # seqs 0..9: the forger's replays are behind
            service.ingest(keys.transitions(0), codec.encode_step_batch(batch))
        inserted = buffer.inserted
        for _ in range(5):
            target, data = forger.make(kind)
            if target == "priorities":
                service.apply_priorities(keys.priorities, data)
            else:
                service.ingest(target, data)
        if kind == "deep_nesting":  # nested lists where the version or the kind belongs: refused as a bad one
            assert set(service.drops.counts) <= {"malformed", "version", "kind"} and service.drops.total == 5, kind
        else:
            assert service.drops.counts == {reason: 5}, kind
        assert buffer.inserted == inserted, kind
