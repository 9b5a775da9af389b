"""Role-kill trials: each run killed at its own time, the worst figures and the passes over all of them."""

from __future__ import annotations

import io

import pytest

from distpatrol.chaos import role_kill


def test_trials_kill_at_jittered_times_and_report_the_worst_and_the_passes(monkeypatch, tmp_path):
    calls = []

    def fake(cfg, out, *, role, kill_at_s, log, **scenario):
        calls.append((out.name, kill_at_s, scenario))
        slow = len(calls) == 2
        return {
            "detected_s": 9.0 if slow else 2.0, "back_s": 5.0, "learner_resumed_s": None if slow else 1.0,
            "workers_on_new_weights_s": 1.5, "messages_lost": 3, "duplicates": 0, "passed": not slow,
        }

    monkeypatch.setattr(role_kill, "chaos_role_kill", fake)
    result = role_kill.chaos_role_kill_trials(
        None, tmp_path, role="replay", trials=3, kill_at_s=10.0, jitter_s=5.0, seed=1, log=io.StringIO(), after_s=7.0,
    )
    assert [name for name, _, _ in calls] == ["trial_00", "trial_01", "trial_02"]
    times = [at for _, at, _ in calls]
    assert all(10.0 <= at <= 15.0 for at in times) and len(set(times)) == 3
    assert all(scenario == {"after_s": 7.0} for _, _, scenario in calls)
    assert result["trials"] == 3 and result["passed"] == 2
    assert result["worst"] == {"detected_s": 9.0, "back_s": 5.0, "learner_resumed_s": 1.0, "workers_on_new_weights_s": 1.5}
    assert result["missing"]["learner_resumed_s"] == 1 and result["messages_lost"] == 9
    assert [r["kill_at_s"] for r in result["results"]] == times


def test_trials_refuse_a_count_below_one():
    with pytest.raises(ValueError, match="trials 0"):
        role_kill.chaos_role_kill_trials(None, None, role="replay", trials=0, kill_at_s=1.0, jitter_s=0.0)
