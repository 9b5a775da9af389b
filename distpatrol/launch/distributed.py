"""backend: ray — the driver: places the roles, follows their progress, evaluates, checkpoints and stops them cleanly."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TextIO

import numpy as np
import torch

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.weights import load_weights_bytes
from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.hosted import HostedLearner, HostedReplay, HostedRole, HostedWorker
from distpatrol.launch.local import Schedule, TrainLog, open_log
from distpatrol.launch.progress import Progress
from distpatrol.launch.ray_backend import RayRoles, node_ip, start_ray, stop_ray, wait
from distpatrol.launch.roles import (
    PERIODIC_SNAPSHOT, env_facts, make_codec, make_keys, newest_replay_snapshots, open_transport, replay_dir, replay_stats,
    resume_replay,
)
from distpatrol.launch.signals import StopRequest
from distpatrol.launch.wiring import metrics_hosts, plan_connects
from distpatrol.learner.checkpoint import latest_checkpoint
from distpatrol.metrics.exporter import TARGETS_FILE, MetricsServer, write_targets
from distpatrol.transport.codec import DecodeError


class WeightsFollower:
    """Keeps the newest Q-network weights the learner published (the driver's evaluation copy)."""

    def __init__(self, cfg: ExperimentConfig, transport):
        facts = env_facts(cfg)
        self.codec = make_codec(cfg, facts)
        self.net = DuelingQNetwork(*facts.planes, preset=cfg.agent.network).eval()
        self.version = 0
        self._newest = None
        transport.subscribe(make_keys(cfg).params("qnet"), self._on_params)

    def _on_params(self, key: str, payload: bytes) -> None:
        try:
            _, msg = self.codec.decode_weights(payload)
        except DecodeError:
            return
        if self._newest is None or msg.version > self._newest.version:
            self._newest = msg

    def current(self) -> torch.nn.Module:
        """The network with the newest weights loaded."""
        msg = self._newest
        if msg is not None and msg.version > self.version:
            load_weights_bytes(self.net, msg.blob)
            self.version = msg.version
        return self.net


def train_distributed(
    cfg: ExperimentConfig, out: Path, *, log: TextIO = sys.stderr, evaluate=None, resume: Path | None = None,
    seconds: float | None = None, on_status=None,
) -> TrainLog:
    """Train with every role a Ray actor until cfg.train.episodes (or learner.steps, or `seconds`, or a signal).

    Writes config.yaml, prometheus_targets.json, checkpoints, train_log.json (with every role's
    last stats) into `out`. On Ctrl-C or SIGTERM the workers stop first, the learner writes a
    last checkpoint, then every actor, Zenoh session, metrics port and the embedded Ray go away.
    `on_status(stats, elapsed_s)` sees every poll of the roles' stats (benchmarks use it) and may
    return actions to take on the roles, callables `action(roles)` of the RayRoles (chaos scenarios do).
    """
    out.mkdir(parents=True, exist_ok=True)
    text = dump_config(cfg)
    (out / "config.yaml").write_text(text)
    # a resumed run's log is opened once the learner is restored: it is cut where its checkpoint was taken
    driver = _Driver(cfg, out, log=log, record=open_log(out) if resume is None else None)
    started_ray = start_ray(cfg, out)
    try:
        with StopRequest() as stop:
            driver.start(text, resume, evaluate)
            while not stop.event.is_set():
                stop.event.wait(cfg.train.status_every_s)
                driver.poll()
                driver.recover()
                driver.evaluate()
                driver.checkpoint()
                elapsed = time.monotonic() - driver.began
                driver.report(elapsed, on_status)
                if driver.schedule.over(driver.stats["learner"]["updates"]) or (seconds is not None and elapsed >= seconds):
                    break
            driver.finish(stop.signal)
    finally:
        driver.close()
        stop_ray(started_ray)
    driver.schedule.write_log(roles=driver.stats)
    return driver.record


class _Driver:
    """The driver's steps over the roles it placed: start, then poll, recover, evaluate, checkpoint and report; finish, close."""

    def __init__(self, cfg: ExperimentConfig, out: Path, *, log: TextIO, record: TrainLog | None):
        self.cfg, self.out, self.log, self.record = cfg, out, log, record
        self.roles: RayRoles | None = None
        self.transport = self.metrics = None
        self.stats: dict = {}
        """The roles' latest stats ("replay", "learner", "workers") and the driver's own ("driver")."""
        self.snapshot: dict = {}
        """The last replay snapshot's figures."""
        self.crash_seen_s: float | None = None
        """Seconds into the run at which the driver last saw a replay service or the learner crashed."""

    def start(self, config_text: str, resume: Path | None, evaluate) -> None:
        """Place the roles, resume them from the checkpoint `resume`, open the driver's transport and metrics, start the loops."""
        cfg = self.cfg
        roles = self.roles = RayRoles(cfg, config_text)
        for info in (*roles.replay_infos, roles.learner_info):
            if info["endpoints"]:
                print(f"[train] {info['role']} on node {info['node']} listens on {', '.join(info['endpoints'])}", file=self.log)
        if resume is not None:
            counters = roles.learner.call(HostedLearner.restore, str(resume))
            resume_replay(
                cfg, lambda shard, folder: roles.replays[shard].call(HostedReplay.restore, folder, timeout=600), resume, self.log
            )
            self.record = open_log(self.out, counters["episodes"])
            for worker, saved in zip(roles.workers, counters["workers"], strict=False):
                if saved is not None:  # None: the worker was down at every checkpoint
                    worker.call(HostedWorker.restore, saved)
        self.transport = open_transport(cfg, connect=plan_connects(cfg, "driver", roles.reported), role="driver")
        self.follower = WeightsFollower(cfg, self.transport)
        if cfg.metrics.enabled:
            bind, shown = metrics_hosts(cfg, node_ip())
            self.metrics = MetricsServer(
                "driver", "0", lambda: self.stats.get("driver", {}), host=bind, port=cfg.metrics.port, advertise=shown
            )
            _write_targets(self.out, self.metrics, roles)
        for role in roles.all:
            role.start_run()
        self.schedule = Schedule(cfg, self.out, self.record, evaluate)
        self.progress = Progress("train", cfg.train.episodes, log=self.log, every_s=5.0)
        self.began = self.last_snapshot = time.monotonic()

    def poll(self) -> None:
        """Log the workers' finished episodes and the learner's loss, tell it the episode count, read every role's stats."""
        roles, record = self.roles, self.record
        for worker in roles.workers:
            for ep in worker.try_call(HostedWorker.drain_episodes, default=[]):
                record.add("episodes", {"episode": len(record.episodes) + 1, **ep})
        done = len(record.episodes)
        roles.learner.try_call(HostedLearner.set_episodes, done)
        self.stats = _poll(roles)
        loss = roles.learner.try_call(HostedLearner.take_loss, default=float("nan"))
        if np.isfinite(loss):
            record.add("updates", {"updates": self.stats["learner"]["updates"], "episode": done, "loss": loss})

    def recover(self) -> None:
        """Start the loops of the roles Ray restarted after a crash: a replay service refilled, a learner reloaded."""
        failed = self.roles.failed()
        for role in failed:
            role.restarts += 1
            self.crash_seen_s = time.monotonic() - self.began
            print(f"[train] {role.name} {role.ident} crashed and is being restarted ({role.restarts})", file=self.log)
            self.roles.refresh(role)
            if role.name == "replay":
                _refill_replay(self.out, self.cfg, self.roles, role.ident, self.log)
            elif role.name == "learner":
                _reload_learner(self.out, self.roles, self.log)
            if self.metrics is not None:  # its metrics moved to a new port
                _write_targets(self.out, self.metrics, self.roles)
            role.start_run()
        if failed:  # the poll may have met a restarted role before its restore: what it holds now
            self.stats = _poll(self.roles)

    def evaluate(self) -> None:
        """Score the newest weights the learner published, if an evaluation is due."""
        self.schedule.evaluate(self.stats["learner"]["updates"], self.follower.current)

    def checkpoint(self) -> None:
        """The periodic replay snapshot (train.replay_snapshot_every_s), then the checkpoint, each when due."""
        t = self.cfg.train
        if t.replay_snapshot_every_s and time.monotonic() - self.last_snapshot >= t.replay_snapshot_every_s:
            shards = self.cfg.replay.shards
            done = [self._replay_snapshot(k, str(replay_dir(self.out, k, shards) / PERIODIC_SNAPSHOT), t.replay_snapshots)
                    for k in range(shards)]
            if all(done):  # a shard that is down keeps the figures of the last complete round
                self.snapshot = {"bytes": sum(d["bytes"] for d in done), "held_s": max(d["held_s"] for d in done),
                                 "seconds": sum(d["seconds"] for d in done)}
            self.last_snapshot = time.monotonic()
        self.schedule.checkpoint(self._save, self._replay_snapshot)

    def report(self, elapsed: float, on_status) -> None:
        """The driver's own stats, the status hook (and its actions), the progress row and the progress line."""
        roles, record, stats, snapshot = self.roles, self.record, self.stats, self.snapshot
        learner, workers = stats["learner"], stats["workers"]
        lag = (learner["version"] - np.mean([w["policy_version"] for w in workers])) * self.cfg.train.weights_every
        stats["driver"] = record.driver_stats(
            policy_lag=lag, worker_restarts=sum(w.restarts for w in roles.workers),
            role_restarts=sum(replay.restarts for replay in roles.replays) + roles.learner.restarts,
            **({"role_crash_seen_s": self.crash_seen_s} if self.crash_seen_s is not None else {}),
            **({"replay_snapshot_s": snapshot["seconds"], "replay_snapshot_held_s": snapshot["held_s"],
                "replay_snapshot_bytes": snapshot["bytes"]} if snapshot else {}),
        )
        if on_status is not None:
            for action in on_status(stats, elapsed) or ():
                action(roles)
        figures = {
            "env_steps_per_s": sum(w["env_steps"] for w in workers) * self.cfg.env.batch / max(elapsed, 1e-9),
            "updates_per_s": learner["updates_per_s"], "replay_size": stats["replay"]["size"],
            "epsilon": float(np.mean([w["epsilon"] for w in workers])), "loss": learner["loss"],
        }
        done = len(record.episodes)
        if record.live.progress_due():
            record.live.progress({"episode": done, "seconds": elapsed, "updates": learner["updates"],
                                  "vae_loss": learner.get("vae_loss", float("nan")), **figures})
        self.progress.update(
            done, env_steps_s=figures["env_steps_per_s"], updates_s=figures["updates_per_s"],
            replay=figures["replay_size"], lag=lag, eps=figures["epsilon"], loss=figures["loss"],
            eval=record.evaluations[-1]["score"] if record.evaluations else float("nan"),
        )

    def finish(self, signal: str | None) -> None:
        """Stop the workers, wait until the replay service has what they sent, save the final checkpoint."""
        roles = self.roles
        self.record.stopped_by = signal
        if signal:
            print(f"\n[train] {signal}: stopping the workers, checkpointing the learner", file=self.log)
        self.progress.close()
        for worker in roles.workers:  # stop stepping, but keep the sessions open until replay has everything
            worker.call(HostedWorker.stop)
        wait([w.running for w in roles.workers if w.running is not None], timeout=60)
        self.stats = _settle(roles) | {"driver": self.stats.get("driver", {})}  # the log keeps the driver's last figures
        self.schedule.finish(lambda folder: roles.learner.call(HostedLearner.save, folder, self._counters()), self._replay_snapshot)

    def close(self) -> None:
        """Close the live log, the driver's transport and metrics endpoint, and every role."""
        if self.record is not None:
            self.record.live.close()
        if self.transport is not None:
            self.transport.close()
        if self.metrics is not None:
            self.metrics.close()
        if self.roles is not None:
            self.roles.close()

    def _save(self, folder: str) -> str | None:
        """Checkpoint the learner into `folder` (None: it is being restarted)."""
        return self.roles.learner.try_call(HostedLearner.save, folder, self._counters())

    def _replay_snapshot(self, shard: int, folder: str, keep: int) -> dict | None:
        """Snapshot replay shard `shard`'s buffer into `folder` (None: it is down)."""
        return self.roles.replays[shard].try_call(HostedReplay.snapshot, folder, keep, timeout=600)

    def _counters(self) -> dict:
        """What a resumed run needs besides the learner: the episode count and each worker's schedule and RNG."""
        return {
            "episodes": len(self.record.episodes),
            "env_steps": sum(w["env_steps"] for w in self.stats["workers"]),
            "workers": [w.saved_counters if w.closed else _fetch_counters(w) for w in self.roles.workers],
        }


def _settle(roles: RayRoles, timeout: float = 10.0) -> dict:
    """Stats once the replay service has accounted for every message the stopped workers sent (or after `timeout`)."""
    deadline = time.monotonic() + timeout
    while True:
        stats = _poll(roles)
        sent = sum(w["messages_sent"] for w in stats["workers"])
        if accounted(stats["replay"]) >= sent or time.monotonic() > deadline:
            return stats
        time.sleep(0.1)


def accounted(replay: dict) -> int:
    """Transition messages the replay service has accounted for: taken in, dropped, in its restored snapshot, or missing (gaps)."""
    lost = replay["gaps"] - replay["restored_gaps"]
    return replay["messages"] + sum(replay["dropped"].values()) + replay["restored_messages"] + lost


def _write_targets(out: Path, metrics: MetricsServer, roles: RayRoles) -> None:
    """The scrape targets of the driver and of every role, as they serve now."""
    infos = [*roles.replay_infos, roles.learner_info, *roles.worker_info]
    write_targets(out / TARGETS_FILE, [metrics.target] + [i["metrics"] for i in infos if i["metrics"]])


def _poll(roles: RayRoles) -> dict:
    """Every role's stats (a closed role, or one being restarted, keeps its last ones)."""
    for role in roles.all:
        if not role.closed:
            role.last_stats = role.try_call(HostedRole.stats, default=role.last_stats)
    stats = {"replay": replay_stats([replay.last_stats for replay in roles.replays]), "learner": roles.learner.last_stats}
    stats["workers"] = [w.last_stats for w in roles.workers]
    published = roles.learner.published  # a poll may already meet a restarted learner, at version 0
    for key in ("version", "vae_version"):
        published[key] = max(published.get(key, 0), (stats["learner"] or {}).get(key, 0))
    return stats


def _reload_learner(out: Path, roles: RayRoles, log: TextIO) -> None:
    """Load the run's newest complete checkpoint into a restarted learner (its loop publishes the weights when it starts).

    Either way its weights versions go on from the newest published before, so the workers take them.
    """
    published, vae_published = (roles.learner.published.get(key, 0) for key in ("version", "vae_version"))
    try:
        folder = latest_checkpoint(out)
    except FileNotFoundError:
        roles.learner.call(HostedLearner.continue_versions, published, vae_published, timeout=600)
        print(f"[train] no checkpoint yet: the restarted learner starts from its initial weights, as version "
              f"{published + 1} on", file=log)
        return
    roles.learner.call(HostedLearner.restore, str(folder), published, vae_published, timeout=600)
    print(f"[train] learner restored from {folder}; its weights go out as version {published + 1} on", file=log)


def _refill_replay(out: Path, cfg: ExperimentConfig, roles: RayRoles, shard: int, log: TextIO) -> None:
    """Load replay shard `shard`'s newest complete snapshot of the run into it, restarted (empty if none)."""
    for folder in newest_replay_snapshots(out, shard, cfg.replay.shards):
        try:
            restored = roles.replays[shard].call(HostedReplay.restore, str(folder), timeout=600)
        except ValueError as error:  # an incomplete or altered snapshot (SnapshotError): try the next newest
            print(f"[train] {folder} cannot be used ({error})", file=log)
            continue
        print(f"[train] replay service restored from {folder}: {restored['size']} transitions", file=log)
        return
    print("[train] no usable replay snapshot: the restarted replay service starts empty", file=log)


def _fetch_counters(worker) -> dict | None:
    """A worker's counters, or its last known ones while it is being restarted (None: never known)."""
    worker.saved_counters = worker.try_call(HostedWorker.counters, default=worker.saved_counters)
    return worker.saved_counters

