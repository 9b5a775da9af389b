"""The roles as the driver calls them in their own processes: each with its Zenoh session, metrics endpoint and typed methods."""

from __future__ import annotations

import os
import threading
import time

import torch

from distpatrol.actors.env_actor import EnvActor
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import EnvFacts, env_facts, make_env_actor, make_learner_actor, make_replay_service, open_transport
from distpatrol.launch.wiring import LOCAL_NODE, metrics_hosts, plan_listeners, reported_endpoints
from distpatrol.learner.learner_actor import LearnerActor
from distpatrol.metrics.exporter import MetricsServer
from distpatrol.replay.service import ReplayService

#: Seconds a worker waits for the replay service and the learner to be connected before it steps.
PEER_WAIT_S = 30.0

#: Seconds `close` waits for the role's loop to return before closing its transport.
STOP_WAIT_S = 15.0


class HostedRole:
    """Builds one role (the `name` of a subclass: replay, learner or worker) and runs it until `close`.

    `node_ip` is the address of the node this process runs on. With `listen` None the role
    plans its own listeners there (transport.host, auto included; see wiring.plan_listeners);
    `describe` reports the endpoints the other roles must dial, and the metrics address. The
    methods of a subclass are the ones the driver calls (backend ray: through the actor handle).
    """

    name: str

    def __init__(
        self, cfg: ExperimentConfig, ident: int, *, listen: list[str] | None = None, connect: list[str],
        node_ip: str = LOCAL_NODE,
    ):
        self.cfg, self.ident, self.node_ip = cfg, ident, node_ip
        if listen is None:
            planned = plan_listeners(cfg, self.name, node_ip, ident=ident)
            listen, self.endpoints = list(planned.bind), list(planned.reported)
        else:
            self.endpoints = list(reported_endpoints(listen, node_ip))
        if cfg.transport.mode == "client":  # open_transport connects to the router and listens nowhere
            self.endpoints = []
        self.transport = open_transport(cfg, listen=listen, connect=connect, role=self.name)
        self._idle = threading.Event()
        self._idle.set()
        self.role = self._build(env_facts(cfg))
        self.metrics = None
        if cfg.metrics.enabled:
            bind, shown = metrics_hosts(cfg, node_ip)
            self.metrics = MetricsServer(self.name, str(ident), self.role.stats, host=bind, port=0, advertise=shown)

    def _build(self, facts: EnvFacts):
        """The role itself, on this process's transport."""
        raise NotImplementedError

    def _begin(self) -> None:
        """What the role does before its loop starts."""

    def describe(self) -> dict:
        """The role, its node, the endpoints it listens on as others dial them, and its metrics endpoint (file_sd entry)."""
        return {
            "role": self.name, "id": self.ident, "node": self.node_ip, "endpoints": self.endpoints,
            "metrics": self.metrics.target if self.metrics else None,
        }

    def stats(self) -> dict:
        """The role's counters, with this process's CPU seconds and pid."""
        return {**self.role.stats(), "cpu_s": time.process_time(), "pid": os.getpid()}

    def run(self) -> int:
        """The role's loop; returns when closed (the replay service serves, and publishes insert credits)."""
        self._idle.clear()
        try:
            self._begin()
            return self.role.run()
        finally:
            self._idle.set()

    def close(self) -> None:
        """Stop the loop, then close the transport and the metrics endpoint."""
        self.role.stop()
        self._idle.wait(STOP_WAIT_S)
        if self.metrics is not None:
            self.metrics.close()
            self.metrics = None
        self.transport.close()


class HostedReplay(HostedRole):
    """The replay service (replay shard `ident`): serves samples and takes transitions while it runs; snapshots and
    restores its buffer."""

    name = "replay"
    role: ReplayService

    def _build(self, facts: EnvFacts) -> ReplayService:
        return make_replay_service(self.cfg, self.transport, facts=facts, shard=self.ident)

    def snapshot(self, folder: str, keep: int) -> dict:
        """Write the buffer to `folder`, keeping `keep` sibling snapshots; the bytes written and the seconds held."""
        return self.role.snapshot(folder, keep)

    def restore(self, folder: str) -> dict:
        """Refill the buffer from a snapshot folder; its stats (SnapshotError, a ValueError, if unusable)."""
        return self.role.restore(folder)

    def set_ingest_delay(self, seconds: float) -> None:
        """Make every ingest sleep `seconds` first (0: full speed again)."""
        self.role.set_ingest_delay(seconds)


class HostedLearner(HostedRole):
    """The learner (learner.threads torch threads): publishes its weights when its loop starts, then trains."""

    name = "learner"
    role: LearnerActor

    def _build(self, facts: EnvFacts) -> LearnerActor:
        return make_learner_actor(self.cfg, self.transport, prefetch=self.cfg.transport.prefetch, facts=facts)

    def _begin(self) -> None:
        self.role.publish_weights()

    def set_episodes(self, episodes: int) -> None:
        """The episodes finished so far (the beta schedule follows them)."""
        self.role.set_episodes(episodes)

    def take_loss(self) -> float:
        """Mean loss since the last call (NaN when no update happened)."""
        return self.role.take_loss()

    def save(self, folder: str, counters: dict) -> str:
        """Checkpoint the learner and the driver's `counters` into `folder`; the folder written."""
        return self.role.save(folder, counters)

    def restore(self, folder: str, min_version: int = 0, min_vae_version: int = 0) -> dict:
        """Load a checkpoint, its weights numbered on from the versions published before; the driver's counters in it."""
        return self.role.restore(folder, min_version, min_vae_version)

    def continue_versions(self, min_version: int, min_vae_version: int) -> None:
        """Number the weights on from the versions published before (a restarted learner with no checkpoint)."""
        self.role.continue_versions(min_version, min_vae_version)

    def update(self) -> dict | None:
        """One update from one sample request; its metrics (None: no batch)."""
        return self.role.update()

    def weights_digest(self) -> str:
        """A digest of the Q-network's weights."""
        return self.role.weights_digest()


class HostedWorker(HostedRole):
    """An env worker on one torch thread (it runs beside the learner on few CPUs); it waits for its peers before it publishes."""

    name = "worker"
    role: EnvActor

    def _build(self, facts: EnvFacts) -> EnvActor:
        torch.set_num_threads(1)
        return make_env_actor(self.cfg, self.ident, self.transport, facts=facts)

    def _begin(self) -> None:
        self.connect()

    def connect(self) -> bool:
        """Wait for the peers (peer mode) and for the replay service's subscription; whether it came."""
        if self.cfg.transport.mode == "peer":
            self.transport.wait_for_peers(2, PEER_WAIT_S)
        return self.role.publisher.wait_matching(PEER_WAIT_S)

    def start(self) -> None:
        """Reset the lakes and send their first states."""
        self.role.start()

    def step(self) -> list[dict]:
        """One env step of every lake; the episodes it finished."""
        return self.role.step()

    def stop(self) -> None:
        """Stop stepping (the session stays open until `close`)."""
        self.role.stop()

    def drain_episodes(self) -> list[dict]:
        """The finished episodes not taken yet."""
        return self.role.drain_episodes()

    def counters(self) -> dict:
        """The worker's schedule position and RNG state, for checkpoints."""
        return self.role.counters()

    def restore(self, counters: dict) -> None:
        """Continue a checkpointed worker (before its loop starts)."""
        self.role.restore(counters)


#: The hosted class of each role.
HOSTED = {cls.name: cls for cls in (HostedReplay, HostedLearner, HostedWorker)}
