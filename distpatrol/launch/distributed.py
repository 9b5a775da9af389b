"""backend: ray — the driver: places the roles, follows their progress, evaluates, checkpoints and stops them cleanly."""

from __future__ import annotations

import json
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
from distpatrol.launch.local import TrainLog, open_log
from distpatrol.launch.progress import Progress
from distpatrol.launch.ray_backend import RayRoles, node_ip, start_ray, stop_ray, wait
from distpatrol.launch.signals import StopRequest
from distpatrol.launch.roles import (
    PERIODIC_SNAPSHOT, env_facts, make_codec, make_keys, newest_replay_snapshots, open_transport, resume_replay, snapshot_replay,
)
from distpatrol.launch.wiring import metrics_hosts, plan_connects
from distpatrol.learner.checkpoint import latest_checkpoint
from distpatrol.metrics.exporter import TARGETS_FILE, MetricsServer, write_targets
from distpatrol.transport.codec import DecodeError



class WeightsFollower:
    """Keeps the newest Q-network weights the learner published (the driver's evaluation copy)."""

    def __init__(self, cfg: ExperimentConfig, transport):
        facts = env_facts(cfg)
        self.codec = make_codec(cfg, facts)
        self.net = DuelingQNetwork(facts.channels, facts.height, facts.width, preset=cfg.agent.network).eval()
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
    return calls to make, [(role, method, args)] with role "replay" or "learner" (chaos scenarios do).
    """
    out.mkdir(parents=True, exist_ok=True)
    text = dump_config(cfg)
    (out / "config.yaml").write_text(text)
    record = open_log(out) if resume is None else None  # a resumed run's log is cut where its checkpoint was taken
    t = cfg.train
    started_ray = start_ray(cfg, out)
    roles = driver = metrics = None
    stats: dict = {}
    try:
        with StopRequest() as stop:
            roles = RayRoles(cfg, text)

            def replay_snapshot(folder: str, keep: int) -> dict | None:  # None: the replay service is down
                return roles.replay.try_call("snapshot", folder, keep, timeout=600)

            for info in (roles.replay_info, roles.learner_info):
                if info["endpoints"]:
                    print(f"[train] {info['role']} on node {info['node']} listens on {', '.join(info['endpoints'])}", file=log)
            if resume is not None:
                counters = roles.learner.call("restore", str(resume))
                resume_replay(lambda folder: roles.replay.call("restore", folder, timeout=600), resume, log)
                record = open_log(out, counters["episodes"])
                for worker, saved in zip(roles.workers, counters["workers"], strict=False):
                    if saved is not None:  # None: the worker was down at every checkpoint
                        worker.call("restore", saved)
            driver = open_transport(cfg, connect=plan_connects(cfg, "driver", roles.reported), role="driver")
            follower = WeightsFollower(cfg, driver)
            if cfg.metrics.enabled:
                bind, shown = metrics_hosts(cfg, node_ip())
                metrics = MetricsServer(
                    "driver", "0", lambda: stats.get("driver", {}), host=bind, port=cfg.metrics.port, advertise=shown
                )
                _write_targets(out, metrics, roles)
            for role in roles.all:
                role.start_run()
            progress = Progress("train", t.episodes, log=log, every_s=5.0)
            next_eval = (len(record.episodes) // t.eval_every + 1) * t.eval_every
            next_ckpt = (len(record.episodes) // t.checkpoint_every + 1) * t.checkpoint_every
            begin = last_snapshot = time.monotonic()
            snapshot: dict = {}  # the last replay snapshot's figures
            while not stop.event.is_set():
                stop.event.wait(t.status_every_s)
                for worker in roles.workers:
                    for ep in worker.try_call("drain_episodes", default=[]):
                        record.add("episodes", {"episode": len(record.episodes) + 1, **ep})
                done = len(record.episodes)
                roles.learner.try_call("set_episodes", done)
                stats = _poll(roles)
                learner = stats["learner"]
                loss = roles.learner.try_call("take_loss", default=float("nan"))
                if np.isfinite(loss):
                    record.add("updates", {"updates": learner["updates"], "episode": done, "loss": loss})
                failed = roles.failed()
                for role in failed:
                    role.restarts += 1
                    print(f"[train] {role.name} {role.ident} crashed and is being restarted ({role.restarts})", file=log)
                    roles.refresh(role)
                    if role.name == "replay":
                        _refill_replay(out, roles, log)
                    elif role.name == "learner":
                        _reload_learner(out, roles, log)
                    if metrics is not None:  # its metrics moved to a new port
                        _write_targets(out, metrics, roles)
                    role.start_run()
                if failed:  # the poll above may have met a restarted role before its restore: what it holds now
                    stats = _poll(roles)
                    learner = stats["learner"]
                if t.replay_snapshot_every_s and time.monotonic() - last_snapshot >= t.replay_snapshot_every_s:
                    snapshot = replay_snapshot(str(out / "replay" / PERIODIC_SNAPSHOT), t.replay_snapshots) or snapshot
                    last_snapshot = time.monotonic()
                if evaluate is not None and done >= next_eval:
                    record.add("evaluations", {"episode": done, "updates": learner["updates"], **evaluate(cfg, follower.current())})
                    next_eval += t.eval_every
                if done >= next_ckpt:
                    record.live.flush()  # the log never lags a checkpoint a run may resume from
                    saved = roles.learner.try_call("save", str(out / "checkpoints" / f"episode_{done:06d}"), _counters(record, roles, stats))
                    if saved is not None:  # None: the learner is being restarted
                        snapshot_replay(cfg, replay_snapshot, Path(saved))
                    next_ckpt += t.checkpoint_every
                elapsed = time.monotonic() - begin
                workers = stats["workers"]
                lag = (learner["version"] - np.mean([w["policy_version"] for w in workers])) * t.weights_every
                stats["driver"] = {
                    "episodes": done, "policy_lag": lag, "worker_restarts": sum(w.restarts for w in roles.workers),
                    "role_restarts": roles.replay.restarts + roles.learner.restarts,
                    **({"replay_snapshot_s": snapshot["seconds"], "replay_snapshot_held_s": snapshot["held_s"],
                        "replay_snapshot_bytes": snapshot["bytes"]} if snapshot else {}),
                    **({"eval_score": record.evaluations[-1]["score"]} if record.evaluations else {}),
                }
                if on_status is not None:
                    for role, method, args in on_status(stats, elapsed) or ():
                        {"replay": roles.replay, "learner": roles.learner}[role].call(method, *args)
                figures = {
                    "env_steps_per_s": sum(w["env_steps"] for w in workers) * cfg.env.batch / max(elapsed, 1e-9),
                    "updates_per_s": learner["updates_per_s"], "replay_size": stats["replay"]["size"],
                    "epsilon": float(np.mean([w["epsilon"] for w in workers])), "loss": learner["loss"],
                }
                if record.live.progress_due():
                    record.live.progress({"episode": done, "seconds": elapsed, "updates": learner["updates"],
                                          "vae_loss": learner.get("vae_loss", float("nan")), **figures})
                progress.update(
                    done, env_steps_s=figures["env_steps_per_s"], updates_s=figures["updates_per_s"],
                    replay=figures["replay_size"], lag=lag, eps=figures["epsilon"], loss=figures["loss"],
                    eval=record.evaluations[-1]["score"] if record.evaluations else float("nan"),
                )
                if done >= t.episodes or (cfg.learner.steps and learner["updates"] >= cfg.learner.steps):
                    break
                if seconds is not None and elapsed >= seconds:
                    break
            record.stopped_by = stop.signal
            if stop.signal:
                print(f"\n[train] {stop.signal}: stopping the workers, checkpointing the learner", file=log)
            progress.close()
            for worker in roles.workers:  # stop stepping, but keep the sessions open until replay has everything
                worker.call("stop")
            wait([w.running for w in roles.workers if w.running is not None], timeout=60)
            stats = _settle(roles)
            final = roles.learner.call("save", str(out / "checkpoints" / "final"), _counters(record, roles, stats))
            record.final_checkpoint = Path(final)
            snapshot_replay(cfg, replay_snapshot, Path(final))
    finally:
        if record is not None:
            record.live.close()
        if driver is not None:
            driver.close()
        if metrics is not None:
            metrics.close()
        if roles is not None:
            roles.close()
        stop_ray(started_ray)
    logged = {"episodes": record.episodes, "evaluations": record.evaluations, "updates": record.updates}
    (out / "train_log.json").write_text(json.dumps({**logged, "roles": stats}, indent=1, default=float))
    return record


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
    infos = [roles.replay_info, roles.learner_info, *roles.worker_info]
    write_targets(out / TARGETS_FILE, [metrics.target] + [i["metrics"] for i in infos if i["metrics"]])


def _poll(roles: RayRoles) -> dict:
    """Every role's stats (a closed role, or one being restarted, keeps its last ones)."""
    for role in roles.all:
        if not role.closed:
            role.last_stats = role.try_call("stats", default=role.last_stats)
    stats = {"replay": roles.replay.last_stats, "learner": roles.learner.last_stats}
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
        roles.learner.call("continue_versions", published, vae_published, timeout=600)
        print(f"[train] no checkpoint yet: the restarted learner starts from its initial weights, as version "
              f"{published + 1} on", file=log)
        return
    roles.learner.call("restore", str(folder), published, vae_published, timeout=600)
    print(f"[train] learner restored from {folder}; its weights go out as version {published + 1} on", file=log)


def _refill_replay(out: Path, roles: RayRoles, log: TextIO) -> None:
    """Load the newest complete replay snapshot of the run into a restarted replay service (empty if none)."""
    for folder in newest_replay_snapshots(out):
        try:
            restored = roles.replay.call("restore", str(folder), timeout=600)
        except ValueError as error:  # an incomplete or altered snapshot (SnapshotError): try the next newest
            print(f"[train] {folder} cannot be used ({error})", file=log)
            continue
        print(f"[train] replay service restored from {folder}: {restored['size']} transitions", file=log)
        return
    print("[train] no usable replay snapshot: the restarted replay service starts empty", file=log)


def _counters(record: TrainLog, roles: RayRoles, stats: dict) -> dict:
    """What a resumed run needs besides the learner: the episode count and each worker's schedule and RNG."""
    return {
        "episodes": len(record.episodes),
        "env_steps": sum(w["env_steps"] for w in stats["workers"]),
        "workers": [w.saved_counters if w.closed else _fetch_counters(w) for w in roles.workers],
    }


def _fetch_counters(worker) -> dict | None:
    """A worker's counters, or its last known ones while it is being restarted (None: never known)."""
    worker.saved_counters = worker.try_call("counters", default=worker.saved_counters)
    return worker.saved_counters

