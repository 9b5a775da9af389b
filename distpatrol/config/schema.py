"""Frozen dataclasses, one per YAML section of a distpatrol config."""

from __future__ import annotations

from dataclasses import dataclass, field

from distpatrol.config.errors import Invalid
from distpatrol.config.fields import param


@dataclass(frozen=True)
class EnvConfig:
    """The patrolling environment: lake, fleet, idleness, reward and observations (paper §3, §4.4-4.6)."""

    map: str = "ypacarai_south"
    """Lake map: a name under configs/maps/ (ypacarai_south, ypacarai), a .txt/.png/.geojson path, or random:<seed>[:<H>x<W>]."""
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
    observation: str = param("paper", choices=("paper", "reference"))
    """paper: 5 channels (navigation, importance, idleness, own position, others); reference: the authors' 4 (trail, others, idleness, importance)."""
    trail_length: int = param(10, ge=1, le=64)
    """Waypoints in the fading own-trail channel of the reference observation."""
    d_safe: float = param(2.0, ge=0.0)
    """Safe consensus: minimum Euclidean distance in cells between any two agents after a move."""
    start_positions: tuple[tuple[int, int], ...] = ()
    """Fixed start cells (row, col), one per agent; empty means random water cells at least start_separation apart."""
    start_separation: float = param(4.0, ge=0.0)
    """Minimum distance in cells between random start cells (raised to d_safe when smaller)."""
    estimator: str = param("myopic", choices=("myopic",))
    """Importance model omega-hat fed by the samples (the paper's Myopic model; more arrive with distpatrol.models)."""
    estimator_radius: float = param(2.0, ge=0.0)
    """Myopic radius in cells: every water cell whose truncated distance to a sample is <= radius takes its value."""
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


@dataclass(frozen=True)
class BenchmarkConfig:
    """Parameters of the ground-truth generators (paper §5.1)."""

    max_peaks: int = param(6, ge=1, le=20)
    """Shekel: the number of peaks is uniform in 1..max_peaks."""
    max_blooms: int = param(6, ge=1, le=20)
    """Algae bloom: the number of blooms is uniform in 1..max_blooms (paper: up to 6)."""
    dt: float = param(0.05, gt=0.0, le=1.0)
    """Algae bloom integration step (paper Table 1: 0.05)."""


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
class ExperimentConfig:
    """A whole distpatrol configuration: one field per YAML section."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The patrolling environment."""
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    """Ground-truth generator parameters."""
    run: RunConfig = field(default_factory=RunConfig)
    """Run naming, outputs and seed."""
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    """The random-fleet simulation job."""
