"""backend: ray — starting or joining Ray, and the roles as Ray actors (the one module that imports ray)."""

from __future__ import annotations

import os
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

# Ray reads this when it is imported: with it, every socket of an embedded Ray stays on 127.0.0.1
# (MACHINE_FACTS §Ray). Set it to 1 beforehand to let a driver advertise a node address instead.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import ray  # noqa: E402
from ray.util.placement_group import placement_group, remove_placement_group  # noqa: E402
from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy  # noqa: E402

from distpatrol.config.load import parse_config  # noqa: E402
from distpatrol.config.schema import ExperimentConfig  # noqa: E402
from distpatrol.launch.hosted import HOSTED, HostedLearner, HostedReplay, HostedRole, HostedWorker  # noqa: E402
from distpatrol.launch.wiring import LISTENING, plan_connects, plan_listeners, role_bundles  # noqa: E402


def start_ray(cfg: ExperimentConfig, run_dir: Path) -> bool:
    """Join the cluster at ray.address, or start an embedded Ray; returns whether this call started it.

    An embedded Ray keeps token authentication on with a fresh token of this run (file mode 0600
    in the run folder, handed to Ray through RAY_AUTH_TOKEN), so it never writes ~/.ray. On a
    cluster the token comes from the environment, as `ray job submit` provides it.
    """
    if ray.is_initialized():
        return False
    r = cfg.ray
    if r.address:
        ray.init(address=r.address, include_dashboard=False, log_to_driver=False)
        return False
    token_file = run_dir / "ray_auth_token"
    if not os.environ.get("RAY_AUTH_TOKEN"):
        run_dir.mkdir(parents=True, exist_ok=True)
        token_file.write_text(secrets.token_hex(32))
        token_file.chmod(0o600)
        os.environ["RAY_AUTH_TOKEN"] = token_file.read_text()
    ray.init(
        address="local", num_cpus=r.num_cpus, num_gpus=0 if not r.learner_gpus else None, include_dashboard=False,
        _node_ip_address=r.node_ip, log_to_driver=False, configure_logging=False,
    )
    return True


def stop_ray(started: bool) -> None:
    """Shut Ray down if this process started it."""
    if started and ray.is_initialized():
        ray.shutdown()


def node_ip() -> str:
    """The address of the Ray node this process (the driver or an actor) runs on, as the cluster knows it."""
    return ray.util.get_node_ip_address()


class _InRay:
    """Builds a hosted role in its Ray actor process from the driver's config text, on the node Ray placed it on."""

    def __init__(self, config_text: str, ident: int, listen: list[str] | None, connect: list[str]):
        cfg = parse_config(ExperimentConfig, config_text, source="driver config")
        super().__init__(cfg, ident, listen=listen, connect=connect, node_ip=node_ip())


class RayReplay(_InRay, HostedReplay):
    """The replay service's Ray actor class."""


class RayLearner(_InRay, HostedLearner):
    """The learner's Ray actor class."""


class RayWorker(_InRay, HostedWorker):
    """An env worker's Ray actor class."""


#: Each role's Ray actor class: its methods take and return plain values (numbers, strings, small dicts),
#: which Ray's control plane carries; the data itself moves over Zenoh.
ACTORS = {cls.name: ray.remote(cls) for cls in (RayReplay, RayLearner, RayWorker)}

#: What a call to an actor that is down (crashed, or being restarted by Ray) or too slow to answer raises.
DOWN = (ray.exceptions.RayActorError, ray.exceptions.ActorUnavailableError, ray.exceptions.GetTimeoutError)


@dataclass
class RemoteRole:
    """A role's actor handle, its in-flight `run` call and what the driver keeps of it across restarts."""

    name: str
    ident: int
    handle: object
    running: object | None = None
    restarts: int = 0
    closed: bool = False
    last_stats: dict | None = None
    """Stats and counters taken just before `close` (a closed role answers no calls)."""
    published: dict = field(default_factory=dict)
    """A learner's newest weights versions seen ("version", "vae_version"): a restarted one numbers on from them."""
    saved_counters: dict | None = None

    def call(self, method: Callable, *args, timeout: float = 30.0):
        """`method` of the role's hosted class (e.g. HostedReplay.snapshot) called in its actor; waits for the result."""
        if getattr(HOSTED[self.name], method.__name__, None) is not method:
            raise TypeError(f"{method.__qualname__} is not a method of the {self.name} role")
        return ray.get(getattr(self.handle, method.__name__).remote(*args), timeout=timeout)

    def try_call(self, method: Callable, *args, default=None, timeout: float = 30.0):
        """Like `call`, but `default` while the actor is down (crashed, or being restarted by Ray)."""
        try:
            return self.call(method, *args, timeout=timeout)
        except DOWN:
            return default

    def close(self, timeout: float = 30.0) -> None:
        """Keep the role's last stats (and a worker's counters), then stop its loop and close it."""
        if self.closed:
            return
        self.last_stats = self.call(HostedRole.stats)
        if self.name == "worker":
            self.saved_counters = self.call(HostedWorker.counters)
        self.call(HostedRole.close, timeout=timeout)
        self.closed = True

    def start_run(self) -> None:
        """Start (or restart) the role's loop."""
        self.running = self.handle.run.remote()


class RayRoles:
    """Places the replay shards (replay.shards, one replay service by default), the learner and the env workers as Ray
    actors in one placement group (wiring.role_bundles: ray.learner_resource and ray.worker_resource, when set,
    put the replay shards and the learner, and the workers, on the nodes started with those custom resources).

    Each role binds on its own node and reports its endpoints from `describe()`: the replay shards are
    placed and ready first, the learner dials what it reported, and the workers dial both
    (`reported`, which the driver dials too). A worker Ray restarts gets the same endpoints.
    """

    def __init__(self, cfg: ExperimentConfig, config_text: str):
        r = cfg.ray
        shards = cfg.replay.shards
        self.group = placement_group(role_bundles(cfg), strategy=r.placement)
        ray.get(self.group.ready(), timeout=60)

        self.reported: dict[str, list[str]] = {}

        def place(index: int, cpus: float, gpus: float, restarts: int, name: str, ident: int) -> RemoteRole:
            bundle = PlacementGroupSchedulingStrategy(self.group, placement_group_bundle_index=index)
            # A listener's endpoints are planned on its bundle's node before it starts, so that a
            # restarted actor (same bundle, same node) binds the same ones and its peers reconnect.
            # In client mode nobody listens: no planning task (its worker process takes a while to start).
            listen = None
            if name in LISTENING and cfg.transport.mode != "client":
                plan = ray.remote(_plan_listeners).options(num_cpus=0.001, scheduling_strategy=bundle)
                listen = ray.get(plan.remote(config_text, name, ident), timeout=60)
            handle = ACTORS[name].options(
                num_cpus=cpus, num_gpus=gpus, max_restarts=restarts, max_concurrency=4, scheduling_strategy=bundle,
            ).remote(config_text, ident, listen, plan_connects(cfg, name, self.reported))
            return RemoteRole(name, ident, handle)

        self.replays = [place(k, r.replay_cpus, 0, r.max_restarts, "replay", k) for k in range(shards)]
        self.replay_infos = [replay.call(HostedRole.describe, timeout=120) for replay in self.replays]
        self.reported["replay"] = [endpoint for info in self.replay_infos for endpoint in info["endpoints"]]
        self.learner = place(shards, r.learner_cpus, r.learner_gpus, r.max_restarts, "learner", 0)
        self.learner_info = self.learner.call(HostedRole.describe, timeout=120)
        self.reported["learner"] = self.learner_info["endpoints"]
        self.workers = [
            place(shards + 1 + w, r.worker_cpus, 0, r.max_restarts, "worker", w) for w in range(cfg.train.workers)
        ]
        self.worker_info = ray.get([w.handle.describe.remote() for w in self.workers], timeout=120)

    def refresh(self, role: RemoteRole, timeout: float = 120.0) -> dict:
        """A restarted role's facts (its new metrics endpoint among them), kept in replay_infos, learner_info or worker_info.

        Waits while Ray is still bringing the actor back (it answers "unavailable" meanwhile).
        """
        deadline = time.monotonic() + timeout
        while True:
            try:
                info = role.call(HostedRole.describe, timeout=max(deadline - time.monotonic(), 1.0))
                break
            except ray.exceptions.ActorUnavailableError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.5)
        if role.name == "learner":
            self.learner_info = info
        else:
            (self.replay_infos if role.name == "replay" else self.worker_info)[role.ident] = info
        return info

    @property
    def all(self) -> list[RemoteRole]:
        """Every role, the replay shards first."""
        return [*self.replays, self.learner, *self.workers]

    def failed(self) -> list[RemoteRole]:
        """Roles whose loop ended with an error (an actor crash); restartable workers get their loop back."""
        pending = {r.running: r for r in self.all if r.running is not None}
        if not pending:
            return []
        done, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0)
        crashed = []
        for ref in done:
            role = pending[ref]
            try:
                ray.get(ref)
                role.running = None
            except (ray.exceptions.RayActorError, ray.exceptions.RayTaskError):
                crashed.append(role)
        return crashed

    def close(self) -> None:
        """Stop and close every role, then free the actors and the placement group."""
        for role in reversed(self.all):
            try:
                role.close()
            except (ray.exceptions.RayError, TimeoutError):
                pass
        for role in self.all:
            ray.kill(role.handle, no_restart=True)
        remove_placement_group(self.group)


def _plan_listeners(config_text: str, role: str, ident: int) -> list[str]:
    """Run on a role's bundle: the endpoints role `ident` will bind there (free ports found on that node)."""
    cfg = parse_config(ExperimentConfig, config_text, source="driver config")
    return list(plan_listeners(cfg, role, node_ip(), ident=ident).bind)


def wait(refs: list, timeout: float) -> None:
    """Wait for `refs` (role loops returning after stop), up to `timeout` seconds."""
    if refs:
        ray.wait(refs, num_returns=len(refs), timeout=timeout)
