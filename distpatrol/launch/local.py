"""backend: local — worker, replay and learner as plain objects in one process, at a fixed act/learn ratio."""

from __future__ import annotations

import copy
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.actors.worker import EnvWorker
from distpatrol.agents.dqn.policy import QPolicy
from distpatrol.agents.dqn.schedules import beta_at
from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.envs import make_vec_env
from distpatrol.launch.progress import Progress
from distpatrol.learner.checkpoint import save_checkpoint
from distpatrol.learner.learner import Learner
from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.rate_limiter import check_rate_limits


@dataclass
class TrainLog:
    """What the loop records: one row per finished episode, per evaluation and per logged update window."""

    episodes: list[dict] = field(default_factory=list)
    evaluations: list[dict] = field(default_factory=list)
    updates: list[dict] = field(default_factory=list)
    final_checkpoint: Path | None = None


def build_roles(cfg: ExperimentConfig):
    """The env worker, the replay buffer and the learner of a local run, wired together."""
    env = make_vec_env(cfg.env, cfg.benchmark, seed=cfg.run.seed)
    shape = (len(env.channels), env.height, env.width)
    learner = Learner(
        config=cfg.learner, preset=cfg.agent.network, input_shape=shape, navigation=env.navigation,
        layout=cfg.env.observation, seed=cfg.run.seed,
    )
    policy = QPolicy(copy.deepcopy(learner.online).eval(), env.batch, device=learner.device, seed=cfg.run.seed)
    worker = EnvWorker(worker_id=0, env=env, policy=policy, agent=cfg.agent, total_episodes=cfg.train.episodes)
    check_rate_limits(cfg.replay, batch_size=cfg.learner.batch_size, inserts_per_step=env.batch * env.n_agents)
    replay = ReplayBuffer(
        cfg.replay, n_agents=env.n_agents, height=env.height, width=env.width,
        trail_length=cfg.env.trail_length, gamma=cfg.learner.gamma, seed=cfg.run.seed,
    )
    return worker, replay, learner


def train_local(cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr, evaluate=None) -> TrainLog:
    """Train until cfg.train.episodes episodes (or learner.steps updates); checkpoints and logs go to `out`.

    `evaluate(cfg, net) -> dict` scores the greedy policy every train.eval_every episodes.
    """
    worker, replay, learner = build_roles(cfg)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    t = cfg.train
    record = TrainLog()
    worker.set_weights(learner.get_weights())
    replay.add(worker.start())
    progress = Progress("train", t.episodes, log=log)
    credit, env_steps, window = 0.0, 0, []
    next_eval, next_ckpt = t.eval_every, t.checkpoint_every
    started = time.perf_counter()
    while len(record.episodes) < t.episodes and (cfg.learner.steps is None or learner.updates < cfg.learner.steps):
        batches, finished = worker.step()
        env_steps += 1
        for batch in batches:
            replay.add(batch)
        credit += t.updates_per_step
        beta = beta_at(cfg.replay, len(record.episodes), t.episodes)
        while credit >= 1.0:
            sample = replay.sample(cfg.learner.batch_size, beta)
            if sample is None:
                credit = 0.0
                break
            metrics, priorities = learner.step(sample)
            replay.update_priorities(sample.info.index, sample.info.generation, priorities)
            window.append(metrics["loss"])
            credit -= 1.0
            if learner.updates % t.weights_every == 0:
                worker.set_weights(learner.get_weights())
        for stats in finished:
            record.episodes.append({"episode": len(record.episodes) + 1, "updates": learner.updates, **stats})
        learner.on_episodes(len(record.episodes))
        done = len(record.episodes)
        if window and (learner.updates % 100 == 0 or finished):
            record.updates.append({"updates": learner.updates, "episode": done, "loss": float(np.mean(window))})
            window = []
        if evaluate is not None and done >= next_eval:
            record.evaluations.append({"episode": done, "updates": learner.updates, **evaluate(cfg, learner.online)})
            next_eval += t.eval_every
        if done >= next_ckpt:
            save_checkpoint(out / "checkpoints" / f"episode_{done:06d}", learner, _counters(record, env_steps, worker))
            next_ckpt += t.checkpoint_every
        elapsed = time.perf_counter() - started
        progress.update(
            done, env_steps_s=env_steps * worker.env.batch / elapsed, updates_s=learner.updates / elapsed,
            eps=float(worker.lake_epsilon.mean()), loss=record.updates[-1]["loss"] if record.updates else float("nan"),
            eval=record.evaluations[-1]["score"] if record.evaluations else float("nan"), replay=len(replay),
        )
    progress.update(len(record.episodes), force=True, updates=learner.updates)
    progress.close()
    final = save_checkpoint(out / "checkpoints" / "final", learner, _counters(record, env_steps, worker))
    record.final_checkpoint = final
    logged = {"episodes": record.episodes, "evaluations": record.evaluations, "updates": record.updates}
    (out / "train_log.json").write_text(json.dumps({**logged, "replay": replay.stats()}, indent=1, default=float))
    return record


def _counters(record: TrainLog, env_steps: int, worker: EnvWorker) -> dict:
    """Loop counters, the epsilon schedule position and the worker's RNG state, as JSON."""
    return {
        "episodes": len(record.episodes),
        "env_steps": env_steps,
        "episodes_started": worker.episodes_started,
        "lake_epsilon": worker.lake_epsilon.tolist(),
        "policy_rng": worker.policy.rng.bit_generator.state,
        "worker_seq": worker.seq,
    }
