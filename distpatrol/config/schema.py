"""Frozen dataclasses, one per YAML section of a distpatrol config."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from distpatrol.config.errors import Invalid
from distpatrol.config.fields import param

#: Bind addresses that listen on every interface of a machine.
WILDCARD_HOSTS = frozenset({"0.0.0.0", "::", "[::]"})

_HOST = re.compile(r"auto|\[?[0-9A-Fa-f:.]+\]?|[A-Za-z0-9.-]+")


def check_host(key: str, host: str, allow_wildcard: bool, opt_in: str) -> None:
    """Invalid(key) unless `host` is auto, an address or a host name, and a wildcard only with the `opt_in` key set."""
    if not _HOST.fullmatch(host):
        raise Invalid(key, f"expected auto, an IP address or a host name, got {host!r}")
    if host in WILDCARD_HOSTS and not allow_wildcard:
        raise Invalid(
            key, f"{host} listens on every interface, public ones included; set {opt_in}: true if that is "
            "what you mean (behind a firewall), or use auto for this node's address",
        )


@dataclass(frozen=True)
class EnvConfig:
    """The patrolling environment: lake, fleet, idleness, reward and observations (paper §3, §4.4-4.6)."""

    map: str = "ypacarai_south"
    """Lake map: a shipped name (ypacarai_south, ypacarai) or one under ./configs/maps/, a .txt/.png/.geojson path, or random:<seed>[:<H>x<W>]."""
    cell_size_m: float = param(80.0, gt=0.0)
    """Cell size in metres used to rasterise GeoJSON maps (the paper's scale: 80 m)."""
    n_agents: int = param(4, ge=1, le=64)
    """Fleet size N (paper Table 1: 4)."""
    batch: int = param(16, ge=1, le=4096)
    """Number of lakes B stepped together by one vectorized environment."""
    benchmark: str = param("shekel", choices=("shekel", "algae_bloom"))
    """Ground truth of the importance map: the Shekel WQP benchmark or the algae bloom simulator."""
    dynamic: bool = False
    """Evolve the ground truth every step (dynamic algae bloom) instead of freezing it."""
    movement_length: int = param(2, ge=1, le=8)
    """Cells crossed by one move (paper d_move = 160 m = 2 cells)."""
    max_distance: float = param(400.0, gt=0.0)
    """Distance budget d_max per agent in cells (paper: 32 km = 400 cells)."""
    kappa: float = param(2.0, ge=0.0, le=10.0)
    """Coverage radius of the neighbourhood N(v) in cells."""
    coverage: str = param("graph", choices=("graph", "euclidean"))
    """N(v) by graph distance over water (the paper) or by a Euclidean disc of radius kappa (the authors' code)."""
    tau: float = param(0.01, gt=0.0, le=1.0)
    """Idleness forgetting factor per step (paper Eq. 1 and Table 1: 0.01)."""
    w_max: float = param(1.0, gt=0.0)
    """Maximum idleness W_MAX."""
    idleness_start: float = param(0.0, ge=0.0)
    """Idleness of every cell at reset (paper: 0; authors' code: 1)."""
    omega0: float = param(1.0, ge=0.0)
    """Intrinsic importance omega0 added to the estimated importance in the reward (omega = omega0 + omega1)."""
    score_omega0: float = param(1.0, ge=0.0)
    """omega0 of the reported patrolling score mean(w * (omega0 + omega1)) over water (1.0 matches the paper's 0.40-0.49)."""
    reward: str = param("paper", choices=("paper", "reference"))
    """paper: Eq. 8 with per-cell redundancy rho; reference: the authors' 100 * (sum dw / S) * (sum omega_hat / S + omega0)."""
    reward_scale: float = param(1.0, gt=0.0)
    """Factor applied to every reward."""
    observation: str = param("paper", choices=("paper", "reference", "window"))
    """paper: 5 channels (navigation, importance, idleness, own position, others); reference: the authors' 4 (trail, others, idleness, importance); window: 9 planes of 48 x 48 on any lake (the 48 x 48 cells around the agent, and the whole lake resampled)."""
    trail_length: int = param(10, ge=1, le=64)
    """Waypoints in the fading own-trail channel of the reference observation."""
    d_safe: float = param(2.0, ge=0.0)
    """Safe consensus: minimum Euclidean distance in cells between any two agents."""
    consensus_whole_move: bool = True
    """Safe consensus keeps d_safe at every instant of a move, the boats moving in straight lines over the step; false: at the landing cells only (the paper's rule)."""
    start_positions: tuple[tuple[int, int], ...] = ()
    """Fixed start cells (row, col), one per agent; empty means random water cells at least start_separation apart."""
    start_separation: float = param(4.0, ge=0.0)
    """Minimum distance in cells between random start cells (raised to d_safe when smaller)."""
    start_lattice: bool = True
    """Draw random starts on one lattice of spacing movement_length (the graph G of the paper), so every agent reaches the same cells by whole moves."""
    estimator: str = param("myopic", choices=("myopic", "rknn", "gp", "vae_unet"))
    """Importance model omega-hat fed by the samples: Myopic, radial kNN, Gaussian process or a trained VAE-UNet (paper §4.7, §5.2)."""
    estimator_radius: float = param(2.0, ge=0.0)
    """Myopic radius in cells: every water cell whose truncated distance to a sample is <= radius takes its value."""
    knn_radius: float = param(3.0, gt=0.0)
    """Radial kNN: samples within this many cells vote, weighted by inverse distance (the authors': 3)."""
    estimator_weights: str = ""
    """VAE-UNet weights (a file written by `distpatrol vae train`); required by estimator vae_unet."""
    vae_samples: int = param(16, ge=1, le=64)
    """VAE-UNet: prior samples averaged per prediction, their spread kept as an uncertainty map (the authors': 1, so their estimate is one random draw)."""
    vae_keep_measured: bool = True
    """VAE-UNet: measured cells take their latest measured value where that value is exact and stays so (no measurement_noise, no env.dynamic: its old measurements go stale); the authors keep the network's value everywhere."""
    measurement_noise: float = param(0.0, ge=0.0)
    """Standard deviation of Gaussian noise added to each measurement (clipped to [0, 1])."""

    def check(self) -> None:
        """Cross-field rules."""
        if self.start_positions and len(self.start_positions) != self.n_agents:
            raise Invalid(
                "start_positions",
                f"needs one (row, col) per agent: {self.n_agents} agents, got {len(self.start_positions)} positions",
            )
        if self.idleness_start > self.w_max:
            raise Invalid("idleness_start", f"must not exceed w_max = {self.w_max}, got {self.idleness_start}")
        if self.estimator == "vae_unet" and not self.estimator_weights:
            raise Invalid("estimator_weights", "estimator vae_unet needs the file of a trained VAE-UNet")


@dataclass(frozen=True)
class BenchmarkConfig:
    """Parameters of the ground-truth generators (paper §5.1)."""

    max_peaks: int = param(6, ge=1, le=20)
    """Shekel: the number of peaks is uniform in 1..max_peaks."""
    max_blooms: int = param(6, ge=1, le=20)
    """Algae bloom: the number of blooms is uniform in 1..max_blooms (paper: up to 6)."""
    dt: float = param(0.05, gt=0.0, le=1.0)
    """Algae bloom integration step (paper Table 1: 0.05)."""
    algae_model: str = param("paper", choices=("paper", "reference"))
    """Algae bloom generator: paper (§5.1: clouds moved by wind and current; max_blooms, dt) or reference (the authors' code, REFERENCE_SPEC §3.2: 1-4 clouds at their reset, binary occupancy; static only)."""


@dataclass(frozen=True)
class ReplayConfig:
    """Prioritized experience replay (paper §4.3): capacity, priorities, rate limiting, n-step."""

    capacity: int = param(200_000, ge=1)
    """Agent-transitions held; the oldest are evicted first."""
    prioritized: bool = True
    """Proportional prioritized sampling (sum tree); false samples uniformly."""
    alpha: float = param(0.2, ge=0.0, le=1.0)
    """Priority exponent: P(i) = p_i^alpha / sum_k p_k^alpha (authors' code: 0.2)."""
    beta0: float = param(0.4, ge=0.0, le=1.0)
    """Importance-sampling exponent at the start of training, annealed to beta_final."""
    beta_final: float = param(1.0, ge=0.0, le=1.0)
    """Importance-sampling exponent at the end of the annealing."""
    beta_fraction: float = param(0.9, gt=0.0, le=1.0)
    """Fraction of training over which beta anneals linearly (authors' code: 0.9)."""
    eps: float = param(1e-6, gt=0.0)
    """Added to every priority so no transition has zero probability."""
    min_size: int = param(1_000, ge=1)
    """Transitions stored before the first sample."""
    samples_per_insert: float | None = param(None, gt=0.0)
    """Optional target of sampled / inserted transitions (Reverb's SampleToInsertRatio); null = no limit."""
    error_buffer: float = param(100_000.0, gt=0.0)
    """Allowed deviation from samples_per_insert, in transitions, before inserts or samples wait."""
    learner_timeout_s: float | None = param(5.0, gt=0.0)
    """With samples_per_insert: seconds without a sample request, once the learner has sampled, after which the
    learner counts as gone (killed, restarting) and the workers keep acting: inserts go on without the ratio, and
    the ones made until it samples again are left out of it; null = the workers wait for the learner."""
    n_step: int = param(1, ge=1, le=32)
    """Transitions carry the discounted n-step return (1 = the paper)."""
    shards: int = param(1, ge=1)
    """Replay services (shards): worker w writes to shard w % shards, the learner samples them as one buffer by their
    priority mass and sends each priority back to the shard holding the item; capacity and min_size are per shard."""


@dataclass(frozen=True)
class AgentConfig:
    """The shared Q-network and the epsilon-greedy safe-consensus policy (paper §4.1-4.5)."""

    network: str = param("fast", choices=("fast", "paper"))
    """fast: strided convolutions, under 1 M parameters (the CPU default); paper: the published layers (GPU)."""
    epsilon_start: float = param(1.0, ge=0.0, le=1.0)
    """Exploration probability of the first episode."""
    epsilon_end: float = param(0.05, ge=0.0, le=1.0)
    """Exploration probability after the decay."""
    epsilon_fraction: float = param(0.5, gt=0.0, le=1.0)
    """Fraction of the training episodes over which epsilon decays (authors' code: 0.5)."""
    epsilon_schedule: str = param("linear", choices=("linear", "exponential"))
    """Shape of the per-episode epsilon decay."""
    init_weights: str = ""
    """Policy weights the Q-network starts from (a policy file, a run folder or pretrained:NAME) to fine-tune them;
    empty: a random initialisation. A resumed run starts from its checkpoint instead."""


@dataclass(frozen=True)
class LearnerConfig:
    """Double DQN updates (paper Eq. 4-7, Table 7)."""

    lr: float = param(4e-4, gt=0.0)
    """Adam learning rate (paper Table 7: 4e-4; authors' code: 1e-4)."""
    batch_size: int = param(64, ge=1)
    """Transitions per update (paper Table 7: 64)."""
    gamma: float = param(0.99, ge=0.0, le=1.0)
    """Discount factor."""
    loss: str = param("mse", choices=("mse", "huber"))
    """Importance-weighted TD loss: mse (the paper) or huber."""
    priority: str = param("abs", choices=("abs", "squared"))
    """New priority p = |delta| (paper Eq. 6) or delta^2 (authors' code)."""
    target_update: str = param("hard", choices=("hard", "soft"))
    """Target network: hard copy every target_period, or Polyak averaging with target_tau."""
    target_period: int = param(500, ge=1)
    """Hard copy period, in units of target_unit (paper: 500 episodes)."""
    target_unit: str = param("episodes", choices=("episodes", "updates"))
    """What target_period counts."""
    target_tau: float = param(0.005, gt=0.0, le=1.0)
    """Soft update rate."""
    grad_clip: float | None = param(None, gt=0.0)
    """Clip the gradient norm to this value; null = off (the paper)."""
    device: str = param("auto", choices=("auto", "cpu", "cuda"))
    """auto takes a CUDA GPU when present."""
    threads: int = param(2, ge=1)
    """torch CPU threads of the learner."""
    steps: int | None = param(None, ge=1)
    """Stop training after this many updates (null: train.episodes decides)."""


@dataclass(frozen=True)
class TrainConfig:
    """The training loop: episodes, the act/learn ratio, evaluation and checkpoints."""

    episodes: int = param(2_000, ge=1)
    """Training episodes (summed over all lakes of all workers; paper: 20,000)."""
    updates_per_step: float = param(1.0, gt=0.0)
    """Learner updates per vectorized env step of a worker (the act/learn ratio)."""
    eval_every: int = param(200, ge=1)
    """Evaluate the greedy policy every this many training episodes."""
    eval_episodes: int = param(16, ge=1)
    """Episodes per in-training evaluation (fixed seeds, epsilon 0)."""
    checkpoint_every: int = param(500, ge=1)
    """Checkpoint every this many training episodes (and at the end)."""
    replay_snapshots: int = param(2, ge=0)
    """Replay snapshots kept under <run>/replay/, one per checkpoint and the periodic one (0: none; a resume then starts with an empty buffer)."""
    replay_snapshot_every_s: float = param(300.0, ge=0.0)
    """backend ray: also snapshot the replay buffer this often (seconds), so a restarted replay service loses at most this much (0: only with checkpoints)."""
    weights_every: int = param(10, ge=1)
    """Publish the learner's weights to the workers every this many updates."""
    workers: int = param(1, ge=1, le=1024)
    """Env workers (each a VecPatrolEnv of env.batch lakes); backend local steps them in turn."""
    status_every_s: float = param(1.0, gt=0.0)
    """backend ray: how often the driver polls the roles for progress and health."""


@dataclass(frozen=True)
class TransportConfig:
    """The data plane: transitions, samples, priorities and parameters between roles (Zenoh or in-process)."""

    kind: str = param("auto", choices=("auto", "zenoh", "loopback"))
    """zenoh: sessions over TCP or TLS; loopback: in-process delivery (backend local only); auto: loopback for local, zenoh for ray."""
    mode: str = param("peer", choices=("peer", "client"))
    """peer: roles connect to each other's listeners; client: every role connects to `router`."""
    host: str = "127.0.0.1"
    """Address the replay service and the learner listen on; auto: each its own node's address (Ray's node IP, 127.0.0.1 for backend local)."""
    allow_wildcard: bool = False
    """Allow a wildcard transport.host (0.0.0.0, [::]), which listens on every interface, public ones included."""
    replay_port: int = param(0, ge=0, le=65535)
    """TCP port of the replay service's listener; 0 picks a free one on its node."""
    learner_port: int = param(0, ge=0, le=65535)
    """TCP port of the learner's listener; 0 picks a free one on its node."""
    router: str = ""
    """client mode: the router's endpoint, tcp/<host>:<port> (tls/<host>:<port> with protocol tls)."""
    protocol: str = param("tcp", choices=("tcp", "tls"))
    """Link protocol of every endpoint: tcp, or tls (needs tls_root_ca, and tls_certificate/tls_private_key to listen)."""
    tls_root_ca: str = ""
    """protocol tls: PEM file of the CA whose certificates the sessions accept (one CA of your own)."""
    tls_certificate: str = ""
    """protocol tls: PEM file of this role's certificate; {role} becomes replay, learner, worker or driver."""
    tls_private_key: str = ""
    """protocol tls: PEM file of the private key of tls_certificate (mode 0600); {role} as there."""
    mtls: bool = False
    """protocol tls: mutual TLS; listeners refuse sessions without a certificate of tls_root_ca, and every role presents its own."""
    shared_memory: bool = False
    """Let Zenoh move large messages through shared memory between processes of one host."""
    max_message_mb: float = param(64.0, gt=0.0)
    """Messages larger than this are dropped before decoding."""
    sample_timeout_s: float = param(5.0, gt=0.0)
    """How long the learner waits for one sample reply before asking again."""
    prefetch: int = param(2, ge=1, le=16)
    """Sample requests the learner keeps in flight while it trains."""

    def check(self) -> None:
        """Cross-field rules."""
        check_host("host", self.host, self.allow_wildcard, "transport.allow_wildcard")
        if self.mode == "client" and not self.router:
            raise Invalid("router", f"client mode needs the router's endpoint, e.g. {self.protocol}/127.0.0.1:7447")
        if self.router and not self.router.startswith(f"{self.protocol}/"):
            raise Invalid("router", f"expected a {self.protocol}/<host>:<port> endpoint (transport.protocol), got {self.router!r}")
        if self.protocol == "tcp":
            named = [k for k in ("tls_root_ca", "tls_certificate", "tls_private_key", "mtls") if getattr(self, k)]
            if named:
                raise Invalid(named[0], "applies to protocol tls only: set transport.protocol: tls")
            return
        if not self.tls_root_ca:
            raise Invalid("tls_root_ca", "protocol tls needs the PEM file of the CA that signs the roles' certificates")
        if bool(self.tls_certificate) != bool(self.tls_private_key):
            missing = "tls_private_key" if self.tls_certificate else "tls_certificate"
            raise Invalid(missing, "tls_certificate and tls_private_key go together")
        if not self.tls_certificate and (self.mtls or self.mode == "peer"):
            why = "mtls" if self.mtls else "peer mode (the replay service and the learner listen)"
            raise Invalid("tls_certificate", f"{why} needs each role's certificate and key")


@dataclass(frozen=True)
class RayConfig:
    """backend ray: where the roles run and what they may use."""

    address: str = ""
    """Empty: start an embedded Ray on this machine; `auto` joins the cluster (ray submit, ray job submit)."""
    num_cpus: int = param(2, ge=1)
    """CPUs of the embedded Ray."""
    node_ip: str = "127.0.0.1"
    """Node address of the embedded Ray (keeps every Ray socket on loopback)."""
    worker_cpus: float = param(0.5, gt=0.0)
    """CPUs reserved per env worker (fractional, so a 2-CPU machine holds every role)."""
    replay_cpus: float = param(0.25, gt=0.0)
    """CPUs reserved for the replay service (each replay shard)."""
    learner_cpus: float = param(0.75, gt=0.0)
    """CPUs reserved for the learner."""
    learner_gpus: float = param(0.0, ge=0.0)
    """GPUs reserved for the learner (1 on a GPU node)."""
    placement: str = param("PACK", choices=("PACK", "SPREAD", "STRICT_PACK", "STRICT_SPREAD"))
    """Placement-group strategy of the roles' bundles."""
    max_restarts: int = param(-1, ge=-1)
    """Times Ray restarts a crashed role (-1: without limit); a restarted replay service or learner reloads its newest snapshot or checkpoint."""
    worker_resource: str = ""
    """Ray custom resource each env worker's bundle asks a little of, so that workers go to nodes started with it (`ray start --resources '{"NAME": 1}'`); empty: any node."""
    learner_resource: str = ""
    """Likewise for the learner's and the replay shards' bundles; empty: any node."""


@dataclass(frozen=True)
class MetricsConfig:
    """Prometheus metrics served by every role."""

    enabled: bool = True
    """Serve /metrics from every role."""
    host: str = "127.0.0.1"
    """Address the metric endpoints listen on; auto: each role's own node address (what prometheus_targets.json then lists)."""
    allow_wildcard: bool = False
    """Allow a wildcard metrics.host (0.0.0.0, [::]); the targets file then lists each node's address."""
    port: int = param(0, ge=0, le=65535)
    """Port of the driver's endpoint; roles take the next ones. 0: free ports."""

    def check(self) -> None:
        """Cross-field rules."""
        check_host("host", self.host, self.allow_wildcard, "metrics.allow_wildcard")


@dataclass(frozen=True)
class EvalConfig:
    """`distpatrol evaluate`: paired episodes, the same seeds for every method."""

    episodes: int = param(100, ge=1)
    """Episodes per method."""
    seed: int = param(1_000_000, ge=0)
    """Episode i of every method uses seed + i."""
    vrp_time_limit_s: float = param(2.0, gt=0.0)
    """OR-Tools search time for the VRP baseline."""


@dataclass(frozen=True)
class RunConfig:
    """Where and how a run is recorded."""

    name: str = "default"
    """Run name: outputs go to <out_dir>/<name>/<timestamp>/."""
    out_dir: str = "runs"
    """Root folder of run outputs."""
    seed: int = param(0, ge=0)
    """Master seed; every episode seed derives from it."""


@dataclass(frozen=True)
class SimulateConfig:
    """`distpatrol simulate`: episodes with a random safe fleet."""

    episodes: int = param(4, ge=1)
    """Episodes to run (spread over env.batch lakes)."""
    epsilon: float = param(1.0, ge=0.0, le=1.0)
    """Probability that an agent draws a random safe action instead of keeping its heading."""


@dataclass(frozen=True)
class VAEConfig:
    """The VAE-UNet importance model: its dataset, training and tuning (paper §4.7, §5.2, Table 3)."""

    width: int = param(16, ge=2, le=64)
    """Base width of the UNet (levels of width .. 16 x width channels; the paper's 32)."""
    snapshots: int = param(10, ge=1, le=1000)
    """Dataset: snapshots of (visit mask, sample map) per ground truth, evenly spread over the mission."""
    mission_steps: int = param(100, ge=1)
    """Dataset: fleet steps of each mission (the authors' 101)."""
    dataset_agents: int = param(4, ge=1, le=64)
    """Dataset: NRPP vehicles sampling each ground truth (paper §5.2: 4)."""
    epochs: int = param(50, ge=1)
    """Training epochs (paper §5.2: 50)."""
    batch_size: int = param(64, ge=1)
    """Training batch (paper: 64)."""
    lr: float | None = param(None, gt=0.0)
    """Adam learning rate; null = Table 3's for the benchmark (algae bloom 2.8e-3, WQP 1.4e-3)."""
    lr_schedule: str = param("cosine", choices=("cosine", "constant"))
    """vae train and tune: cosine (lr decays to 0 along a cosine over the run's epochs, batch by batch) or constant (the authors')."""
    recon_weight: float | None = param(None, ge=0.0)
    """beta0 of Eq. 12; null = Table 3's for the benchmark."""
    kl_weight: float | None = param(None, ge=0.0)
    """beta1 of Eq. 12; null = Table 3's for the benchmark."""
    perceptual_weight: float | None = param(None, ge=0.0)
    """beta2 of Eq. 12; null = Table 3's for the benchmark."""
    perceptual: str = "random_conv"
    """Perceptual features: random_conv (a fixed-seed frozen conv stack), vgg16:<path to torchvision VGG16 weights>, or none."""
    threads: int = param(2, ge=1, le=256)
    """Torch threads for training."""
    seed: int = param(0, ge=0)
    """Seed of the weights' initialisation, the shuffling and the noise."""
    online: bool = False
    """distpatrol train: keep training the workers' VAE-UNet estimator (env.estimator vae_unet) in the learner, from examples the workers send."""
    examples_every: int = param(100, ge=1)
    """Online: each worker sends one (observation, ground truth) example per lake every this many env steps."""
    online_every: int = param(10, ge=1)
    """Online: the learner makes one VAE update per this many Q-network updates, once it holds online_batch examples."""
    online_batch: int = param(16, ge=2)
    """Online: examples per VAE update, drawn from the learner's buffer (at least 2, for BatchNorm)."""
    online_buffer: int = param(2048, ge=2)
    """Online: the most recent examples the learner keeps; each one past it pushes out the oldest (counted)."""
    weights_every: int = param(10, ge=1)
    """Online: publish the VAE weights to the workers every this many VAE updates."""

    def check(self) -> None:
        """Cross-field rules."""
        if self.online_buffer < self.online_batch:
            raise Invalid("online_buffer", f"must hold at least online_batch = {self.online_batch} examples, got {self.online_buffer}")


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole distpatrol configuration: one field per YAML section."""

    backend: str = param("local", choices=("local", "ray"))
    """local: every role in one process at a fixed act/learn ratio; ray: each role a Ray actor, data over Zenoh."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """The patrolling environment."""
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    """Ground-truth generator parameters."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run naming, outputs and seed."""
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    """The random-fleet simulation job."""
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    """Prioritized experience replay."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Q-network preset and exploration."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """Double DQN updates."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """The training loop."""
    evaluate: EvalConfig = field(default_factory=EvalConfig)
    """Paired evaluation."""
    transport: TransportConfig = field(default_factory=TransportConfig)
    """The data plane between roles."""
    ray: RayConfig = field(default_factory=RayConfig)
    """Placement and resources of the Ray roles."""
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    """Prometheus endpoints."""
    vae: VAEConfig = field(default_factory=VAEConfig)
    """The VAE-UNet importance model's dataset and training."""

    def check(self) -> None:
        """Cross-section rules."""
        if self.backend == "ray" and self.transport.kind == "loopback":
            raise Invalid("transport.kind", "backend ray runs roles in separate processes: it needs transport.kind zenoh")
        if self.vae.online and self.env.estimator != "vae_unet":
            raise Invalid("vae.online", f"online VAE training needs env.estimator vae_unet, got {self.env.estimator}")
        if self.benchmark.algae_model == "reference" and self.env.benchmark == "algae_bloom" and self.env.dynamic:
            raise Invalid("benchmark.algae_model", "reference is the authors' static algae bloom; env.dynamic needs algae_model paper")
        if self.replay.shards > self.train.workers:
            raise Invalid("replay.shards", f"{self.replay.shards} shards for {self.train.workers} workers: a shard would get none")
