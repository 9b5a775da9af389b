"""Build the three roles and their transport from a config: the one composition both backends use."""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from distpatrol.actors.env_actor import EnvActor
from distpatrol.actors.worker import EnvWorker
from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.agents.dqn.policy import QPolicy, starting_network
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.trainer import VAEHyper
from distpatrol.launch.envs import make_vec_env
from distpatrol.learner.learner import Learner
from distpatrol.learner.learner_actor import LearnerActor
from distpatrol.learner.online_vae import OnlineVAE
from distpatrol.models.vae_checkpoint import load_vae
from distpatrol.models.vae_step import VAEUpdate
from distpatrol.replay.buffer import ReplayBuffer
from distpatrol.replay.rate_limiter import check_rate_limits
from distpatrol.replay.service import ReplayService
from distpatrol.replay.shards import shard_of
from distpatrol.transport.codec import Codec, Limits
from distpatrol.transport.endpoints import TlsFiles
from distpatrol.transport.keys import Keys

#: Worker w's environment seed is run.seed + w * WORKER_SEED_STRIDE (worker 0 keeps run.seed).
WORKER_SEED_STRIDE = 1_000_003


@dataclass(frozen=True)
class EnvFacts:
    """What the learner and the codec need to know of the environment: shapes and the navigation plane."""

    planes: tuple[int, int, int]
    """(C, H, W) of an agent's observation planes (the network's input)."""
    height: int
    width: int
    n_agents: int
    trail_length: int
    navigation: np.ndarray


def env_facts(cfg: ExperimentConfig) -> EnvFacts:
    """Shapes of the configured environment (built with a single lake)."""
    env = make_vec_env(dataclasses.replace(cfg.env, batch=1), cfg.benchmark, seed=cfg.run.seed)
    return EnvFacts(env.observation_shape, env.height, env.width, env.n_agents, cfg.env.trail_length, env.navigation)


def make_codec(cfg: ExperimentConfig, facts: EnvFacts) -> Codec:
    """The strict codec with shapes and limits from the config."""
    limits = Limits(
        n_agents=facts.n_agents, height=facts.height, width=facts.width, trail_length=facts.trail_length,
        max_lakes=cfg.env.batch, max_sample=cfg.learner.batch_size,
        max_message_bytes=int(cfg.transport.max_message_mb * 2**20),
    )
    return Codec(limits)


def make_keys(cfg: ExperimentConfig) -> Keys:
    """The run's key expressions."""
    return Keys(cfg.run.name)


def worker_seed(cfg: ExperimentConfig, worker_id: int) -> int:
    """Seed of worker `worker_id`'s environment and exploration."""
    return cfg.run.seed + worker_id * WORKER_SEED_STRIDE


def make_env_actor(cfg: ExperimentConfig, worker_id: int, transport, facts: EnvFacts | None = None) -> EnvActor:
    """An env worker whose Q-network starts from the learner's initial weights (same seed) on the CPU."""
    facts = facts or env_facts(cfg)
    seed = worker_seed(cfg, worker_id)
    env = make_vec_env(cfg.env, cfg.benchmark, seed=seed)
    torch.manual_seed(cfg.run.seed)
    net = DuelingQNetwork(*facts.planes, preset=cfg.agent.network).eval()
    policy = QPolicy(net, env.batch, device=torch.device("cpu"), seed=seed)
    worker = EnvWorker(
        worker_id=worker_id, env=env, policy=policy, agent=cfg.agent, total_episodes=cfg.train.episodes,
        n_workers=cfg.train.workers,
    )
    credits = cfg.replay.samples_per_insert is not None
    every = cfg.vae.examples_every if cfg.vae.online else None
    keys = make_keys(cfg).replay_shards(cfg.replay.shards)[shard_of(worker_id, cfg.replay.shards)]
    return EnvActor(worker, make_codec(cfg, facts), keys, transport, credits=credits, vae_examples_every=every)


def make_replay_service(cfg: ExperimentConfig, transport, *, facts: EnvFacts | None = None, shard: int = 0) -> ReplayService:
    """Replay shard `shard` (the replay service, with one): its buffer behind the transport, attached (subscribed,
    serving, and publishing credits once run)."""
    facts = facts or env_facts(cfg)
    shards = cfg.replay.shards
    workers = sum(shard_of(w, shards) == shard for w in range(cfg.train.workers))
    check_rate_limits(cfg.replay, batch_size=cfg.learner.batch_size, inserts_per_step=cfg.env.batch * facts.n_agents * workers)
    buffer = ReplayBuffer(
        cfg.replay, n_agents=facts.n_agents, height=facts.height, width=facts.width,
        trail_length=facts.trail_length, gamma=cfg.learner.gamma, seed=cfg.run.seed + shard,
    )
    service = ReplayService(
        buffer, make_codec(cfg, facts), make_keys(cfg).replay_shards(shards)[shard], n_workers=cfg.train.workers,
        shard=shard, shards=shards,
    )
    service.attach(transport)
    return service


def make_learner_actor(cfg: ExperimentConfig, transport, *, prefetch: int, facts: EnvFacts | None = None) -> LearnerActor:
    """The learner behind the transport (prefetch 0: one synchronous request per update), training the VAE too with vae.online."""
    facts = facts or env_facts(cfg)
    learner = Learner(
        config=cfg.learner, preset=cfg.agent.network, input_shape=facts.planes,
        navigation=facts.navigation, layout=cfg.env.observation, seed=cfg.run.seed,
    )
    if (start := initial_network(cfg, facts)) is not None:
        learner.start_from(start)
    return LearnerActor(
        learner, make_codec(cfg, facts), make_keys(cfg), transport, replay=cfg.replay,
        total_episodes=cfg.train.episodes, weights_every=cfg.train.weights_every, prefetch=prefetch,
        timeout_s=cfg.transport.sample_timeout_s, vae=make_online_vae(cfg, facts, learner.device) if cfg.vae.online else None,
        seed=cfg.run.seed,
    )


def initial_network(cfg: ExperimentConfig, facts: EnvFacts) -> DuelingQNetwork | None:
    """The network agent.init_weights names, checked against the one this run trains; None without agent.init_weights."""
    if not cfg.agent.init_weights:
        return None
    return starting_network(cfg.agent.init_weights, preset=cfg.agent.network, input_shape=facts.planes,
                            layout=cfg.env.observation)


def make_online_vae(cfg: ExperimentConfig, facts: EnvFacts, device: torch.device) -> OnlineVAE:
    """The learner's online VAE: the workers' starting weights (env.estimator_weights), Adam and the loss of vae.*."""
    mask = facts.navigation > 0
    model, _ = load_vae(cfg.env.estimator_weights)
    hyper = VAEHyper.resolve(cfg.vae, cfg.env.benchmark)
    update = VAEUpdate(model, mask, lr=hyper.lr, weights=hyper.weights, perceptual=cfg.vae.perceptual, device=device)
    return OnlineVAE(update, cfg.vae, height=mask.shape[0], width=mask.shape[1], seed=cfg.run.seed)


def tls_files(cfg: ExperimentConfig, role: str) -> TlsFiles | None:
    """The PEM files `role` uses with transport.protocol tls ({role} in the paths becomes its name), else None."""
    t = cfg.transport
    if t.protocol != "tls":
        return None
    return TlsFiles(
        t.tls_root_ca, t.tls_certificate.replace("{role}", role), t.tls_private_key.replace("{role}", role), t.mtls
    )


def open_transport(cfg: ExperimentConfig, *, listen: list[str] = (), connect: list[str] = (), role: str = "driver"):
    """The configured transport for one process of `role`: loopback (local only) or a Zenoh session."""
    kind = cfg.transport.kind
    if kind == "auto":
        kind = "loopback" if cfg.backend == "local" else "zenoh"
    if kind == "loopback":
        from distpatrol.transport.loopback import LoopbackBus, LoopbackTransport

        return LoopbackTransport(LoopbackBus())
    from distpatrol.transport.zenoh import ZenohTransport

    t = cfg.transport
    if t.mode == "client":
        listen, connect = [], [t.router]
    return ZenohTransport(
        mode=t.mode, listen=list(listen), connect=list(connect), shared_memory=t.shared_memory, tls=tls_files(cfg, role)
    )


def replay_stats(shards: list[dict | None]) -> dict | None:
    """The replay service's stats; with replay.shards >= 2, each shard's ("shards") and their counters summed
    (drops by reason; the pid per shard only)."""
    if len(shards) == 1:
        return shards[0]
    known = [s for s in shards if s is not None]
    summed = {key: sum(s[key] for s in known) for key, value in (known[0] if known else {}).items()
              if isinstance(value, int | float) and not isinstance(value, bool) and key != "pid"}
    dropped = sum((Counter(s["dropped"]) for s in known), Counter())
    return {**summed, "dropped": dict(dropped), "shards": shards}


#: The replay snapshot the driver refreshes every train.replay_snapshot_every_s, under <run>/replay/ (of each shard).
PERIODIC_SNAPSHOT = "periodic"


def replay_dir(run_dir: Path, shard: int = 0, shards: int = 1) -> Path:
    """Where replay shard `shard` keeps its snapshots: <run>/replay, or <run>/replay/shard_<shard> with replay.shards >= 2."""
    folder = Path(run_dir) / "replay"
    return folder if shards == 1 else folder / f"shard_{shard}"


def newest_replay_snapshots(run_dir: Path, shard: int = 0, shards: int = 1) -> list[Path]:
    """Replay shard `shard`'s snapshot folders of the run, newest first (the ones being written excluded)."""
    folder = replay_dir(run_dir, shard, shards)
    found = [p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")] if folder.is_dir() else []
    return sorted(found, key=lambda p: p.stat().st_mtime, reverse=True)


def replay_snapshot_dir(checkpoint: Path, shard: int = 0, shards: int = 1) -> Path:
    """Where replay shard `shard`'s snapshot taken with a checkpoint lives: <replay_dir>/<checkpoint name>."""
    checkpoint = Path(checkpoint)
    return replay_dir(checkpoint.parent.parent, shard, shards) / checkpoint.name


def snapshot_replay(cfg: ExperimentConfig, snapshot, checkpoint: Path) -> None:
    """Have each replay shard (`snapshot(shard, folder, keep)`, a call) write its snapshot for `checkpoint`, if the
    config keeps any."""
    if cfg.train.replay_snapshots:
        for shard in range(cfg.replay.shards):
            snapshot(shard, str(replay_snapshot_dir(checkpoint, shard, cfg.replay.shards)), cfg.train.replay_snapshots)


def resume_replay(cfg: ExperimentConfig, restore, checkpoint: Path, log) -> None:
    """Refill each replay shard (`restore(shard, folder)`, a call) from its snapshot of `checkpoint`, or say it starts empty."""
    for shard in range(cfg.replay.shards):
        folder = replay_snapshot_dir(checkpoint, shard, cfg.replay.shards)
        if not folder.is_dir():
            print(f"[train] no replay snapshot at {folder}: the replay buffer starts empty", file=log)
            continue
        stats = restore(shard, str(folder))
        print(f"[train] replay restored from {folder}: {stats['size']} transitions", file=log)
