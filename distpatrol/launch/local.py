"""backend: local — worker, replay and learner roles as plain objects in one process, at a fixed act/learn ratio."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.progress import Progress
from distpatrol.launch.signals import StopRequest
from distpatrol.launch.roles import env_facts, make_env_actor, make_learner_actor, make_replay_service, open_transport


@dataclass
class TrainLog:
    """What the loop records: one row per finished episode, per evaluation and per logged update window."""

    episodes: list[dict] = field(default_factory=list)
    evaluations: list[dict] = field(default_factory=list)
    updates: list[dict] = field(default_factory=list)
    final_checkpoint: Path | None = None
    stopped_by: str | None = None
    """The signal that ended training early (SIGINT, SIGTERM), if any."""


def resumed_log(out: Path, episodes: int) -> TrainLog:
    """The log of a run being resumed: its train_log.json cut at the checkpoint's episode count (NaN rows if absent)."""
    path = out / "train_log.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        rows = saved["episodes"][:episodes]
        if len(rows) == episodes:
            cut = rows[-1].get("updates", float("inf")) if rows else 0
            return TrainLog(
                episodes=rows, evaluations=[e for e in saved["evaluations"] if e["episode"] <= episodes],
                updates=[u for u in saved["updates"] if u["updates"] <= cut],
            )
    return TrainLog(episodes=[{"episode": i + 1, "score": float("nan"), "return": float("nan")} for i in range(episodes)])


def train_local(cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr, evaluate=None, resume: Path | None = None) -> TrainLog:
    """Train until cfg.train.episodes episodes (or learner.steps updates); checkpoints and logs go to `out`.

    The workers step in turn; after each step the learner makes train.updates_per_step updates
    (carried over as credit), each a synchronous sample request through the transport.
    `evaluate(cfg, net) -> dict` scores the greedy policy every train.eval_every episodes.
    `resume` is a checkpoint folder whose learner and counters the run continues from.
    """
    facts = env_facts(cfg)
    transport = open_transport(cfg)
    service = make_replay_service(cfg, transport, facts=facts)
    learner = make_learner_actor(cfg, transport, prefetch=0, facts=facts)
    actors = [make_env_actor(cfg, w, transport, facts=facts) for w in range(cfg.train.workers)]
    record = TrainLog()
    env_steps = 0
    if resume is not None:
        counters = learner.restore(str(resume))
        record = resumed_log(out, counters["episodes"])
        env_steps = counters["env_steps"]
        for actor, saved in zip(actors, counters["workers"]):
            actor.worker.restore(saved)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    t = cfg.train
    learner.publish_weights()
    for actor in actors:
        actor.start()
    progress = Progress("train", t.episodes, log=log)
    credit = 0.0
    next_eval = (len(record.episodes) // t.eval_every + 1) * t.eval_every
    next_ckpt = (len(record.episodes) // t.checkpoint_every + 1) * t.checkpoint_every
    started = time.perf_counter()
    steps_before = env_steps
    with StopRequest() as stop:
        try:
            while len(record.episodes) < t.episodes and (cfg.learner.steps is None or learner.learner.updates < cfg.learner.steps):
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
                        record.episodes.append({"episode": len(record.episodes) + 1, "updates": learner.learner.updates, **stats})
                    learner.set_episodes(len(record.episodes))
                    done = len(record.episodes)
                    updates = learner.learner.updates
                    if learner.loss_window and (updates % 100 == 0 or finished):
                        record.updates.append({"updates": updates, "episode": done, "loss": learner.take_loss()})
                    if evaluate is not None and done >= next_eval:
                        record.evaluations.append({"episode": done, "updates": updates, **evaluate(cfg, learner.learner.online)})
                        next_eval += t.eval_every
                    if done >= next_ckpt:
                        learner.save(str(out / "checkpoints" / f"episode_{done:06d}"), _counters(record, env_steps, actors))
                        next_ckpt += t.checkpoint_every
                elapsed = time.perf_counter() - started
                progress.update(
                    len(record.episodes), env_steps_s=(env_steps - steps_before) * cfg.env.batch / elapsed,
                    updates_s=learner.learner.updates / elapsed, eps=float(np.mean([a.worker.lake_epsilon.mean() for a in actors])),
                    loss=record.updates[-1]["loss"] if record.updates else float("nan"),
                    eval=record.evaluations[-1]["score"] if record.evaluations else float("nan"), replay=len(service.buffer),
                )
        finally:
            progress.update(len(record.episodes), force=True, updates=learner.learner.updates)
            progress.close()
            final = Path(learner.save(str(out / "checkpoints" / "final"), _counters(record, env_steps, actors)))
            record.final_checkpoint = final
            logged = {"episodes": record.episodes, "evaluations": record.evaluations, "updates": record.updates}
            (out / "train_log.json").write_text(json.dumps({**logged, "replay": service.stats()}, indent=1, default=float))
            transport.close()
    return record


def _counters(record: TrainLog, env_steps: int, actors) -> dict:
    """Loop counters and each worker's schedule position and RNG state, as JSON."""
    return {"episodes": len(record.episodes), "env_steps": env_steps, "workers": [a.worker.counters() for a in actors]}
