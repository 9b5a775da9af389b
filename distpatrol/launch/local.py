"""backend: local — worker, replay and learner roles as plain objects in one process, at a fixed act/learn ratio.

Also what both backends' training loops share: the run's log (TrainLog), its schedule of evaluations
and checkpoints, and its ending (Schedule).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.actors.worker_state import capture_actor, restore_actor
from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.progress import Progress
from distpatrol.launch.run_log import RunLog
from distpatrol.launch.roles import (
    env_facts,
    make_env_actor,
    make_learner_actor,
    make_replay_service,
    open_transport,
    replay_stats,
    resume_replay,
    snapshot_replay,
)
from distpatrol.launch.signals import StopRequest
from distpatrol.launch.wiring import metrics_hosts
from distpatrol.learner.checkpoint import load_checkpoint_arrays
from distpatrol.metrics.exporter import TARGETS_FILE, MetricsServer, write_targets


@dataclass
class TrainLog:
    """What the loop records: one row per finished episode, per evaluation and per logged update window.

    Every row also goes to the run's live log (`RunLog`), which a resumed run continues.
    """

    live: RunLog
    episodes: list[dict] = field(default_factory=list)
    evaluations: list[dict] = field(default_factory=list)
    updates: list[dict] = field(default_factory=list)
    final_checkpoint: Path | None = None
    stopped_by: str | None = None
    """The signal that ended training early (SIGINT, SIGTERM), if any."""

    def add(self, kind: str, row: dict) -> None:
        """Record `row` in `kind` (episodes, evaluations or updates) and write it to the live log."""
        getattr(self, kind).append(row)
        self.live.write(kind, row)

    def driver_stats(self, **figures) -> dict:
        """The driver's figures for its metrics: episodes so far, `figures` and the latest evaluation score."""
        last = self.evaluations[-1:]
        return {"episodes": len(self.episodes), **figures, **({"eval_score": last[0]["score"]} if last else {})}


def open_log(out: Path, resume_episodes: int | None = None) -> TrainLog:
    """A new run's log, or a resumed one's: its live log cut at the checkpoint's episode count and kept going."""
    live = RunLog(out, resume_episodes=resume_episodes)
    kept = live.kept
    record = TrainLog(live=live, episodes=kept["episodes"], evaluations=kept["evaluations"], updates=kept["updates"])
    for missing in range(len(record.episodes) + 1, (resume_episodes or 0) + 1):  # a log lost: only the count is known
        record.add("episodes", {"episode": missing, "score": float("nan"), "return": float("nan")})
    return record


class Schedule:
    """When a run evaluates and checkpoints, by finished episodes, and how it ends: the one schedule of both backends.

    An evaluation is due every train.eval_every episodes (late ones catch up, one a call); a
    checkpoint once past each multiple of train.checkpoint_every, saved as
    checkpoints/episode_NNNNNN with its replay snapshot. `finish` saves checkpoints/final the same
    way, `write_log` writes train_log.json. `save(folder)` saves the learner (None: it is down)
    and `snapshot(shard, folder, keep)` a replay shard's buffer.
    """

    def __init__(self, cfg: ExperimentConfig, out: Path, record: TrainLog, evaluate=None):
        t = cfg.train
        self.cfg, self.out, self.record, self._evaluate = cfg, out, record, evaluate
        self.next_eval = (len(record.episodes) // t.eval_every + 1) * t.eval_every
        self.next_checkpoint = (len(record.episodes) // t.checkpoint_every + 1) * t.checkpoint_every

    def over(self, updates: int) -> bool:
        """Whether the run has its train.episodes episodes, or its learner.steps updates."""
        steps = self.cfg.learner.steps
        return len(self.record.episodes) >= self.cfg.train.episodes or (steps is not None and updates >= steps)

    def evaluate(self, updates: int, net: Callable) -> None:
        """Score the greedy policy of `net()` (`evaluate(cfg, net)`) if an evaluation is due."""
        done = len(self.record.episodes)
        if self._evaluate is None or done < self.next_eval:
            return
        self.record.add("evaluations", {"episode": done, "updates": updates, **self._evaluate(self.cfg, net())})
        self.next_eval += self.cfg.train.eval_every

    def checkpoint(self, save: Callable, snapshot: Callable) -> None:
        """Save a checkpoint if one is due, the live log flushed first (it never lags a checkpoint a run may resume from)."""
        done, every = len(self.record.episodes), self.cfg.train.checkpoint_every
        if done < self.next_checkpoint:
            return
        self.record.live.flush()
        self._save(f"episode_{done:06d}", save, snapshot)
        self.next_checkpoint = (done // every + 1) * every

    def finish(self, save: Callable, snapshot: Callable) -> None:
        """Save the final checkpoint (record.final_checkpoint)."""
        self.record.final_checkpoint = self._save("final", save, snapshot)

    def write_log(self, **stats) -> None:
        """train_log.json: the episodes, evaluations and updates, and `stats` (the roles' last ones)."""
        record = self.record
        logged = {"episodes": record.episodes, "evaluations": record.evaluations, "updates": record.updates}
        (self.out / "train_log.json").write_text(json.dumps({**logged, **stats}, indent=1, default=float))

    def _save(self, name: str, save: Callable, snapshot: Callable) -> Path | None:
        saved = save(str(self.out / "checkpoints" / name))
        if saved is None:
            return None
        snapshot_replay(self.cfg, snapshot, Path(saved))
        return Path(saved)


def train_local(cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr, evaluate=None, resume: Path | None = None) -> TrainLog:
    """Train until cfg.train.episodes episodes (or learner.steps updates); checkpoints and logs go to `out`.

    The workers step in turn; after each step the learner makes train.updates_per_step updates
    (carried over as credit), each a synchronous sample request through the transport.
    `evaluate(cfg, net) -> dict` scores the greedy policy every train.eval_every episodes.
    `resume` is a checkpoint folder whose learner and counters the run continues from: with the
    replay snapshot and worker states saved with it, exactly as the run would have gone on.
    """
    facts = env_facts(cfg)
    transport = open_transport(cfg)
    services = [make_replay_service(cfg, transport, facts=facts, shard=k) for k in range(cfg.replay.shards)]
    learner = make_learner_actor(cfg, transport, prefetch=0, facts=facts)
    actors = [make_env_actor(cfg, w, transport, facts=facts) for w in range(cfg.train.workers)]
    env_steps, credit, exact = 0, 0.0, False
    if resume is None:
        record = open_log(out)
    else:
        counters = learner.restore(str(resume))
        resume_replay(cfg, lambda shard, folder: services[shard].restore(folder), resume, log)
        record = open_log(out, counters["episodes"])
        env_steps, credit = counters["env_steps"], counters.get("credit", 0.0)
        exact = _restore_workers(actors, counters["workers"], load_checkpoint_arrays(resume))
        if exact:
            learner.workers_restored([actor.vae.version for actor in actors if actor.vae is not None])
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    t = cfg.train
    if not exact:  # a worker restored mid-episode acts on the weights it had and has sent its lakes' states
        learner.publish_weights()
        for actor in actors:
            actor.start()
    learner.set_episodes(len(record.episodes))
    driver = _DriverStats(record)
    roles = {"replay": services, "learner": [learner], "worker": actors, "driver": [driver]}
    metrics = serve_metrics(cfg, out, roles) if cfg.metrics.enabled else []
    progress = Progress("train", t.episodes, log=log)
    schedule = Schedule(cfg, out, record, evaluate)

    def save(folder: str) -> str:
        return learner.save(folder, *_counters(record, env_steps, credit, actors))

    def snapshot(shard: int, folder: str, keep: int) -> dict:
        return services[shard].snapshot(folder, keep)

    started = time.perf_counter()
    steps_before = env_steps
    with StopRequest() as stop:
        try:
            while not schedule.over(learner.learner.updates):
                if stop.event.is_set():
                    record.stopped_by = stop.signal
                    print(f"\n[train] {stop.signal}: checkpointing and stopping", file=log)
                    break
                for actor in actors:
                    finished = actor.step()
                    env_steps += 1
                    credit += t.updates_per_step
                    while credit >= 1.0:
                        if learner.update() is None:
                            credit = 0.0
                            break
                        credit -= 1.0
                    for stats in finished:
                        record.add("episodes", {"episode": len(record.episodes) + 1, "updates": learner.learner.updates, **stats})
                    learner.set_episodes(len(record.episodes))
                    done = len(record.episodes)
                    updates = learner.learner.updates
                    if learner.loss_window and (updates % 100 == 0 or finished):
                        record.add("updates", {"updates": updates, "episode": done, "loss": learner.take_loss()})
                    schedule.evaluate(updates, lambda: learner.learner.online)
                schedule.checkpoint(save, snapshot)  # after every worker's step, where a resumed run carries on exactly
                elapsed = time.perf_counter() - started
                figures = {
                    "env_steps_per_s": (env_steps - steps_before) * cfg.env.batch / elapsed,
                    "updates_per_s": learner.learner.updates / elapsed,
                    "epsilon": float(np.mean([a.worker.lake_epsilon.mean() for a in actors])),
                    "loss": record.updates[-1]["loss"] if record.updates else float("nan"),
                    "replay_size": sum(len(service.buffer) for service in services),
                }
                if record.live.progress_due():
                    vae_loss = learner.stats().get("vae_loss", float("nan"))
                    record.live.progress({"episode": len(record.episodes), "seconds": elapsed, "updates": learner.learner.updates,
                                          "vae_loss": vae_loss, **figures})
                progress.update(
                    len(record.episodes), env_steps_s=figures["env_steps_per_s"], updates_s=figures["updates_per_s"],
                    eps=figures["epsilon"], loss=figures["loss"],
                    eval=record.evaluations[-1]["score"] if record.evaluations else float("nan"), replay=figures["replay_size"],
                )
        finally:
            progress.update(len(record.episodes), force=True, updates=learner.learner.updates)
            progress.close()
            record.live.close()
            for server in metrics:
                server.close()
            schedule.finish(save, snapshot)
            schedule.write_log(replay=replay_stats([service.stats() for service in services]))
            transport.close()
    return record


@dataclass
class _DriverStats:
    """The driver's figures of a local run, as backend ray's driver exports them (no restarts, no lag here)."""

    record: TrainLog

    def stats(self) -> dict:
        """Episodes so far and the latest evaluation score."""
        return self.record.driver_stats(policy_lag=0.0, worker_restarts=0, role_restarts=0)


def serve_metrics(cfg: ExperimentConfig, out: Path, roles: dict[str, list]) -> list[MetricsServer]:
    """A Prometheus endpoint per role object (name: objects), as backend ray serves them, listed in the run's targets file."""
    bind, shown = metrics_hosts(cfg)
    servers = [
        MetricsServer(name, str(i), role.stats, host=bind, port=0, advertise=shown)
        for name, group in roles.items() for i, role in enumerate(group)
    ]
    write_targets(out / TARGETS_FILE, [server.target for server in servers])
    return servers


def _counters(record: TrainLog, env_steps: int, credit: float, actors) -> tuple[dict, dict]:
    """Loop counters and each worker's whole state (JSON, and arrays keyed "<worker>/<path>"), for an exact resume."""
    workers, arrays = [], {}
    for index, actor in enumerate(actors):
        state_arrays, state = capture_actor(actor)
        workers.append({**actor.worker.counters(), "state": state})
        arrays |= {f"{index}/{path}": array for path, array in state_arrays.items()}
    return {"episodes": len(record.episodes), "env_steps": env_steps, "credit": credit, "workers": workers}, arrays


def _restore_workers(actors, saved: list[dict], arrays: dict) -> bool:
    """Restore each worker's whole state if the checkpoint has it (True), else its schedule and RNG only (False)."""
    exact = bool(arrays) and all("state" in s for s in saved) and len(saved) == len(actors)
    for index, (actor, counters) in enumerate(zip(actors, saved, strict=False)):
        if exact:
            prefix = f"{index}/"
            mine = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
            restore_actor(actor, mine, counters["state"])
        else:
            actor.worker.restore(counters)
    return exact
