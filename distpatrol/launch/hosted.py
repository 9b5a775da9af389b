"""HostedRole: one role built from the config in its own process, with its Zenoh session and metrics endpoint."""

from __future__ import annotations

import os
import threading
import time

import torch

from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.roles import env_facts, make_env_actor, make_learner_actor, make_replay_service, open_transport
from distpatrol.launch.wiring import LOCAL_NODE, metrics_hosts, plan_listeners, reported_endpoints
from distpatrol.metrics.exporter import MetricsServer

#: Role methods the driver may call, per role.
CALLS = {
    "replay": ("stats", "snapshot", "restore", "set_ingest_delay"),
    "learner": ("stats", "publish_weights", "set_episodes", "save", "restore", "continue_versions", "take_loss", "update", "weights_digest"),
    "worker": ("stats", "drain_episodes", "counters", "restore", "start", "step", "connect", "stop"),
}

#: Seconds a worker waits for the replay service and the learner to be connected before it steps.
PEER_WAIT_S = 30.0

#: Seconds `close` waits for the role's loop to return before closing its transport.
STOP_WAIT_S = 15.0


class HostedRole:
    """Builds `role` (replay, learner or worker) and runs it until `close`.

    Workers use one torch thread (they run beside the learner on few CPUs); the learner uses
    learner.threads. A worker waits for its peers before publishing, so no message goes out
    before the replay service subscribes.

    `node_ip` is the address of the node this process runs on. With `listen` None the role
    plans its own listeners there (transport.host, auto included; see wiring.plan_listeners);
    `describe` reports the endpoints the other roles must dial, and the metrics address.
    """

    def __init__(
        self, role: str, cfg: ExperimentConfig, ident: int, *, listen: list[str] | None = None, connect: list[str],
        node_ip: str = LOCAL_NODE,
    ):
        if role not in CALLS:
            raise ValueError(f"unknown role {role!r}; known: {', '.join(CALLS)}")
        self.name, self.cfg, self.ident, self.node_ip = role, cfg, ident, node_ip
        if listen is None:
            planned = plan_listeners(cfg, role, node_ip)
            listen, self.endpoints = list(planned.bind), list(planned.reported)
        else:
            self.endpoints = list(reported_endpoints(listen, node_ip))
        if cfg.transport.mode == "client":  # open_transport connects to the router and listens nowhere
            self.endpoints = []
        self.transport = open_transport(cfg, listen=listen, connect=connect, role=role)
        self._closed = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        facts = env_facts(cfg)
        if role == "replay":
            self.role = make_replay_service(cfg, self.transport, facts=facts)
        elif role == "learner":
            self.role = make_learner_actor(cfg, self.transport, prefetch=cfg.transport.prefetch, facts=facts)
        else:
            torch.set_num_threads(1)
            self.role = make_env_actor(cfg, ident, self.transport, facts=facts)
        self.metrics = None
        if cfg.metrics.enabled:
            bind, shown = metrics_hosts(cfg, node_ip)
            self.metrics = MetricsServer(role, str(ident), self.role.stats, host=bind, port=0, advertise=shown)

    def describe(self) -> dict:
        """The role, its node, the endpoints it listens on as others dial them, and its metrics endpoint (file_sd entry)."""
        return {
            "role": self.name, "id": self.ident, "node": self.node_ip, "endpoints": self.endpoints,
            "metrics": self.metrics.target if self.metrics else None,
        }

    def run(self) -> int:
        """The role's loop; returns when closed (the replay service serves, and publishes insert credits)."""
        self._idle.clear()
        try:
            if self.name == "worker":
                self.connect()
            if self.name == "learner":
                self.role.publish_weights()
            return self.role.run()
        finally:
            self._idle.set()

    def connect(self) -> bool:
        """A worker waits for its peers (peer mode) and for the replay service's subscription."""
        if self.cfg.transport.mode == "peer":
            self.transport.wait_for_peers(2, PEER_WAIT_S)
        return self.role.publisher.wait_matching(PEER_WAIT_S)

    def call(self, method: str, args: list):
        """A whitelisted method of the role."""
        if method not in CALLS[self.name]:
            raise ValueError(f"{self.name} has no remote method {method!r}; allowed: {', '.join(CALLS[self.name])}")
        result = getattr(self, method)() if method == "connect" else getattr(self.role, method)(*args)
        if method == "stats":
            result = {**result, "cpu_s": time.process_time(), "pid": os.getpid()}
        return result

    def close(self) -> None:
        """Stop the loop, then close the transport and the metrics endpoint."""
        self._closed.set()
        self.role.stop()
        self._idle.wait(STOP_WAIT_S)
        if self.metrics is not None:
            self.metrics.close()
            self.metrics = None
        self.transport.close()
