"""backend: local — worker, replay and learner roles as plain objects in one process, at a fixed act/learn ratio."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.actors.worker_state import capture_actor, restore_actor
from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.progress import Progress
from distpatrol.launch.roles import (
    env_facts,
    make_env_actor,
    make_learner_actor,
    make_replay_service,
    open_transport,
    resume_replay,
    snapshot_replay,
)
from distpatrol.launch.signals import StopRequest
from distpatrol.learner.checkpoint import load_checkpoint_arrays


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
    `resume` is a checkpoint folder whose learner and counters the run continues from: with the
    replay snapshot and worker states saved with it, exactly as the run would have gone on.
    """
    facts = env_facts(cfg)
    transport = open_transport(cfg)
    service = make_replay_service(cfg, transport, facts=facts)
    learner = make_learner_actor(cfg, transport, prefetch=0, facts=facts)
    actors = [make_env_actor(cfg, w, transport, facts=facts) for w in range(cfg.train.workers)]
    record = TrainLog()
    env_steps, credit, exact = 0, 0.0, False
    if resume is not None:
        counters = learner.restore(str(resume))
        resume_replay(service.restore, resume, log)
        record = resumed_log(out, counters["episodes"])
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
    progress = Progress("train", t.episodes, log=log)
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
                done = len(record.episodes)
                if done >= next_ckpt:  # after every worker's step, where a resumed run carries on exactly
                    saved = learner.save(str(out / "checkpoints" / f"episode_{done:06d}"), *_counters(record, env_steps, credit, actors))
                    snapshot_replay(cfg, service.snapshot, Path(saved))
                    next_ckpt = (done // t.checkpoint_every + 1) * t.checkpoint_every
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
            final = Path(learner.save(str(out / "checkpoints" / "final"), *_counters(record, env_steps, credit, actors)))
            snapshot_replay(cfg, service.snapshot, final)
            record.final_checkpoint = final
            logged = {"episodes": record.episodes, "evaluations": record.evaluations, "updates": record.updates}
            (out / "train_log.json").write_text(json.dumps({**logged, "replay": service.stats()}, indent=1, default=float))
            transport.close()
    return record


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
