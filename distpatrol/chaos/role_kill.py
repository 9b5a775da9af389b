"""The replay service or the learner killed with SIGKILL mid-run: restarted by Ray, refilled or reloaded, losses counted."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import accounted, train_distributed
from distpatrol.learner.checkpoint import latest_checkpoint

#: The learner must notice a dead replay service within this many seconds...
DETECT_BUDGET_S = 10.0
#: ...and train again this soon after a restarted role answers.
RESUME_BUDGET_S = 10.0
#: A killed learner must be training again from its last checkpoint this soon after the kill.
LEARNER_BUDGET_S = 120.0
#: Workers must act on the restarted learner's weights this soon after it answers.
WEIGHTS_BUDGET_S = 30.0
#: Seconds before the kill over which the workers' env steps per second are measured.
RATE_WINDOW_S = 30.0


@dataclasses.dataclass
class _Kill:
    """The status hook: kills `role` once, then times detection, restart, training and the workers' weights."""

    role: str
    kill_at_s: float
    out: Path
    """The run folder, where the checkpoint a killed learner comes back from is read at the kill."""
    killed_pid: int | None = None
    killed_s: float | None = None
    before: dict = dataclasses.field(default_factory=dict)
    detected_s: float | None = None
    back_s: float | None = None
    back: dict = dataclasses.field(default_factory=dict)
    resumed_s: float | None = None
    weights_s: float | None = None
    env_steps_while_down: int = 0
    env_steps_per_s: dict = dataclasses.field(default_factory=dict)
    polls: list = dataclasses.field(default_factory=list)
    """(elapsed, env steps) of the polls before the kill."""
    snapshot: dict = dataclasses.field(default_factory=dict)
    restarts: dict = dataclasses.field(default_factory=dict)
    """The driver's last counts of role and worker restarts."""
    restarts_at_kill: int = 0
    """The driver's role restarts at the kill: the killed role is back once it has counted one more."""
    checkpoint: dict = dataclasses.field(default_factory=dict)
    """The newest complete checkpoint at the kill (folder, updates): what a killed learner comes back from."""

    def __call__(self, stats: dict, elapsed: float) -> None:
        victim, learner, workers = _victim(stats[self.role]), stats["learner"], stats["workers"]
        self.snapshot = {k: v for k, v in stats["driver"].items() if k.startswith("replay_snapshot")} or self.snapshot
        self.restarts = {k: stats["driver"][k] for k in ("role_restarts", "worker_restarts")}
        env_steps = sum(w["env_steps"] for w in workers)
        if self.killed_pid is None:
            self.polls.append((elapsed, env_steps))
            if elapsed >= self.kill_at_s:
                self.env_steps_per_s["before_kill"] = _rate(self.polls, RATE_WINDOW_S)
                self.killed_pid, self.killed_s = victim["pid"], elapsed
                self.restarts_at_kill = self.restarts["role_restarts"]
                self.before = {"updates": learner["updates"], "size": stats["replay"]["size"], "env_steps": env_steps,
                               "version": learner["version"], "timeouts": learner["dropped"].get("timeout", 0)}
                self.checkpoint = _newest_checkpoint(self.out)  # no save is in flight: the driver calls this hook
                os.kill(victim["pid"], signal.SIGKILL)
            return
        since = elapsed - self.killed_s
        timed_out = learner["dropped"].get("timeout", 0) > self.before["timeouts"]  # with shards: one of them is silent
        if self.detected_s is None and (victim["pid"] != self.killed_pid or learner.get("replay_unreachable_s", 0) > 0
                                        or timed_out):
            # the driver restarts a crashed role before this hook sees the poll: when it saw the crash, if it did
            seen = stats["driver"].get("role_crash_seen_s")
            self.detected_s = seen - self.killed_s if seen is not None and seen >= self.killed_s else since
        if self.back_s is None:
            # back once the driver has restarted it (and restored it): a poll may meet the new process before that
            if victim["pid"] != self.killed_pid and self.restarts["role_restarts"] > self.restarts_at_kill:
                self.back_s = since
                self.back = {"updates": learner["updates"], "size": stats["replay"]["size"], "version": learner["version"]}
                self.env_steps_while_down = env_steps - self.before["env_steps"]
                self.env_steps_per_s["while_down"] = round(self.env_steps_while_down / max(since, 1e-9), 1)
            return
        if self.resumed_s is None and learner["updates"] > self.back["updates"]:
            self.resumed_s = since - self.back_s
        if self.weights_s is None and min(w["policy_version"] for w in workers) > self.before["version"]:
            self.weights_s = since - self.back_s


def chaos_role_kill(
    cfg: ExperimentConfig, out: Path, *, role: str, kill_at_s: float = 90.0, after_s: float = 60.0,
    snapshot_every_s: float = 30.0, log: TextIO = sys.stderr,
) -> dict:
    """Run `cfg`, SIGKILL `role` ("replay" or "learner"; with replay.shards >= 2, replay shard 0) at `kill_at_s`, go on
    `after_s` more.

    The replay service comes back refilled from the newest snapshot (one every
    `snapshot_every_s`); the learner from the newest checkpoint (every train.checkpoint_every
    episodes). Returns how long until the loss was noticed, until the restarted role answered,
    until the learner trained again and until every worker acted on weights newer than before
    the kill; and, for the replay service, the transition messages lost (sequence gaps after the
    restore) and whether every message the workers sent is accounted for exactly, with no duplicate.
    """
    if role not in ("replay", "learner"):
        raise ValueError(f"role {role!r}: expected replay or learner")
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, eval_every=10**9, replay_snapshot_every_s=snapshot_every_s,
    ))
    hook = _Kill(role=role, kill_at_s=kill_at_s, out=out)
    began = time.monotonic()
    train_distributed(cfg, out, log=log, seconds=kill_at_s + after_s, on_status=hook)
    settled = json.loads((out / "train_log.json").read_text())["roles"]  # once every sent message arrived
    replay, sent = settled["replay"], sum(w["messages_sent"] for w in settled["workers"])
    result = {
        "bench": f"chaos_{role}_kill", "wall_s": round(time.monotonic() - began, 1),
        "detected_s": _round(hook.detected_s), "back_s": _round(hook.back_s), "learner_resumed_s": _round(hook.resumed_s),
        "workers_on_new_weights_s": _round(hook.weights_s),
        "learner_updates": {"before_kill": hook.before.get("updates"), "checkpoint": hook.checkpoint.get("updates"),
                            "after_restart": hook.back.get("updates"), "at_end": settled["learner"]["updates"]},
        "checkpoint_at_kill": hook.checkpoint.get("folder"),
        "env_steps_while_down": hook.env_steps_while_down, "env_steps_per_s": hook.env_steps_per_s,
        "restarts": hook.restarts, "messages_sent": sent, "messages_lost": replay["gaps"] - replay["restored_gaps"],
        "accounted_exactly": accounted(replay) == sent, "duplicates": replay["dropped"].get("duplicate", 0),
    }
    if role == "replay":
        result |= {
            "snapshot_every_s": snapshot_every_s, "last_snapshot": hook.snapshot,
            "replay_size": {"before_kill": hook.before.get("size"), "restored": hook.back.get("size")},
            "within_budgets": None not in (hook.detected_s, hook.resumed_s)
            and hook.detected_s <= DETECT_BUDGET_S and hook.resumed_s <= RESUME_BUDGET_S,
        }
        if cfg.replay.shards > 1:  # shard 0 was killed: the learner must have trained on the others meanwhile
            while_down = (hook.back.get("updates") or 0) - (hook.before.get("updates") or 0)
            result |= {"learner_updates_while_down": while_down, "within_budgets": result["within_budgets"] and while_down > 0}
    else:
        result["within_budgets"] = None not in (hook.back_s, hook.resumed_s, hook.weights_s) \
            and hook.back_s + hook.resumed_s <= LEARNER_BUDGET_S and hook.weights_s <= WEIGHTS_BUDGET_S
    # only the killed role restarted: nothing else crashed
    result["passed"] = bool(result["within_budgets"] and result["accounted_exactly"] and not result["duplicates"]
                            and hook.restarts == {"role_restarts": 1, "worker_restarts": 0})
    return result


def _victim(stats: dict) -> dict:
    """The stats of the role a kill targets: with replay.shards >= 2, replay shard 0 (the others keep serving)."""
    return stats["shards"][0] if "shards" in stats else stats


def _newest_checkpoint(out: Path) -> dict:
    """The folder name and updates of the run's newest complete checkpoint; empty when there is none."""
    try:
        folder = latest_checkpoint(out)
    except FileNotFoundError:
        return {}
    return {"folder": folder.name, "updates": json.loads((folder / "state.json").read_text())["updates"]}


def chaos_role_kill_trials(
    cfg: ExperimentConfig, out: Path, *, role: str, trials: int, kill_at_s: float, jitter_s: float, seed: int = 0,
    log: TextIO = sys.stderr, **scenario,
) -> dict:
    """`chaos_role_kill` `trials` times, each a fresh run in out/trial_NN killed at kill_at_s + U(0, jitter_s).

    Returns every trial's figures and, over the trials, how many passed (within the budgets, accounted
    for exactly, no duplicate, nothing but the killed role restarted) and the worst of each time.
    """
    if trials < 1 or jitter_s < 0:
        raise ValueError(f"trials {trials}, jitter {jitter_s}: expected trials >= 1 and jitter >= 0")
    rng = np.random.default_rng(seed)
    results = []
    for trial in range(trials):
        at = round(kill_at_s + rng.uniform(0.0, jitter_s), 2)
        print(f"[chaos] {role}-kill trial {trial + 1}/{trials}: kill at {at} s", file=log)
        result = chaos_role_kill(cfg, out / f"trial_{trial:02d}", role=role, kill_at_s=at, log=log, **scenario)
        results.append({"kill_at_s": at, **result})
    times = ("detected_s", "back_s", "learner_resumed_s", "workers_on_new_weights_s")
    return {
        "bench": f"chaos_{role}_kill_trials", "trials": trials, "passed": sum(r["passed"] for r in results),
        "worst": {key: max((r[key] for r in results if r[key] is not None), default=None) for key in times},
        "missing": {key: sum(r[key] is None for r in results) for key in times},
        "messages_lost": sum(r["messages_lost"] for r in results), "duplicates": sum(r["duplicates"] for r in results),
        "results": results,
    }


def _rate(polls: list, window_s: float) -> float | None:
    """Env steps per second over the last `window_s` of (elapsed, env steps) polls (None: under two polls)."""
    end_s, end = polls[-1]
    start_s, start = next(((t, n) for t, n in polls if t >= end_s - window_s), polls[0])
    return round((end - start) / (end_s - start_s), 1) if end_s > start_s else None


def _round(value: float | None) -> float | None:
    return round(value, 1) if value is not None else None
