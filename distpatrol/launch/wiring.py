"""Who listens where and connects to whom: each role's Zenoh endpoints and metrics address, from the config."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from distpatrol.config.schema import ExperimentConfig
from distpatrol.transport.endpoints import free_port, is_wildcard, make_endpoint, split_endpoint

#: The roles that listen in peer mode (everyone else only connects).
LISTENING = ("replay", "learner")

#: Peer mode: whose reported endpoints each role connects to.
CONNECTS_TO = {"replay": (), "learner": ("replay",), "worker": ("replay", "learner"), "driver": ("learner",)}

#: The address a backend-local process (and an embedded Ray) stands for "this node".
LOCAL_NODE = "127.0.0.1"


def bind_host(host: str, node_ip: str) -> str:
    """The address to bind for a configured `host`: the node's own for auto, else `host` itself."""
    return node_ip if host == "auto" else host


def reachable_host(host: str, node_ip: str) -> str:
    """The address other nodes reach a listener bound for `host` on: the node's for auto and for wildcards."""
    bound = bind_host(host, node_ip)
    return node_ip if is_wildcard(bound) else bound


@dataclass(frozen=True)
class Listeners:
    """A role's listen endpoints (`bind`) and the same as the other roles must dial them (`reported`)."""

    bind: tuple[str, ...] = ()
    reported: tuple[str, ...] = ()


def plan_listeners(
    cfg: ExperimentConfig, role: str, node_ip: str = LOCAL_NODE, *, find_port: Callable[[str], int] = free_port,
    ident: int = 0,
) -> Listeners:
    """Where `role` (instance `ident`: replay shard k) listens, decided in its own process on its own node (`node_ip`).

    Peer mode: the replay service and the learner listen on transport.host (auto: `node_ip`) at
    their configured port (replay shard k: replay_port + k), or `find_port(host)` (one free on this
    node); a wildcard bind is reported as `node_ip`.
    Client mode, and every other role: nowhere.
    """
    t = cfg.transport
    if t.mode == "client" or role not in LISTENING:
        return Listeners()
    host = bind_host(t.host, node_ip)
    configured = getattr(t, f"{role}_port")
    port = configured + ident if configured else find_port(host)
    return Listeners(
        (make_endpoint(t.protocol, host, port),), (make_endpoint(t.protocol, reachable_host(t.host, node_ip), port),)
    )


def reported_endpoints(listen: Sequence[str], node_ip: str) -> tuple[str, ...]:
    """Endpoints given explicitly to listen on, as the other roles dial them (a wildcard becomes `node_ip`)."""
    out = []
    for endpoint in listen:
        protocol, host, port = split_endpoint(endpoint)
        out.append(make_endpoint(protocol, reachable_host(host, node_ip), port))
    return tuple(out)


def plan_connects(cfg: ExperimentConfig, role: str, reported: Mapping[str, Sequence[str]]) -> list[str]:
    """What `role` connects to: the router (client mode), else the endpoints its peers reported from `describe()`.

    The replay service is placed and ready first, then the learner (which dials it), then the
    workers and the driver; a missing report is a ValueError naming the role.
    """
    t = cfg.transport
    if t.mode == "client":
        return [t.router]
    if role not in CONNECTS_TO:
        raise ValueError(f"unknown role {role!r}; known: {', '.join(CONNECTS_TO)}")
    missing = [peer for peer in CONNECTS_TO[role] if not reported.get(peer)]
    if missing:
        raise ValueError(f"{role} connects to {', '.join(missing)}, which reported no endpoint yet")
    return [endpoint for peer in CONNECTS_TO[role] for endpoint in reported[peer]]


def metrics_hosts(cfg: ExperimentConfig, node_ip: str = LOCAL_NODE) -> tuple[str, str]:
    """(address a role's metrics endpoint binds, address prometheus_targets.json lists for it)."""
    host = cfg.metrics.host
    return bind_host(host, node_ip).strip("[]"), reachable_host(host, node_ip)


#: How much of ray.worker_resource / ray.learner_resource each bundle asks for: a node started with {"NAME": 1} holds
#: a thousand bundles of that kind (Ray counts custom resources to 1e-4).
PLACEMENT_UNIT = 0.001


def role_bundles(cfg: ExperimentConfig) -> list[dict[str, float]]:
    """The placement-group bundles of backend ray, in placement order: the replay shards, the learner, the workers.

    Each asks for its role's CPUs (the learner also for its GPUs) and, when ray.learner_resource
    (replay shards and learner) or ray.worker_resource (workers) names a custom resource, for
    PLACEMENT_UNIT of it, so that Ray puts it on a node started with that resource.
    """
    r = cfg.ray

    def tagged(resources: dict[str, float], name: str) -> dict[str, float]:
        return {**resources, name: PLACEMENT_UNIT} if name else resources

    bundles = [tagged({"CPU": r.replay_cpus}, r.learner_resource) for _ in range(cfg.replay.shards)]
    learner = {"CPU": r.learner_cpus, **({"GPU": r.learner_gpus} if r.learner_gpus else {})}
    bundles.append(tagged(learner, r.learner_resource))
    bundles += [tagged({"CPU": r.worker_cpus}, r.worker_resource) for _ in range(cfg.train.workers)]
    return bundles
