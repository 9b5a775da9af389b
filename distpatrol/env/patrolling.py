"""VecPatrolEnv: B lakes x N agents of the Non-Homogeneous Patrolling Problem, stepped as arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from distpatrol.config.schema import EnvConfig
from distpatrol.core import Estimator
from distpatrol.env.consensus import Consensus, safe_consensus
from distpatrol.env.coverage import build_neighbourhood
from distpatrol.env.fleet import check_fixed_starts, lattice_cells, random_starts
from distpatrol.env.frames import lake_frame
from distpatrol.env.metrics import step_metrics
from distpatrol.env.moves import build_move_table
from distpatrol.env.observations import CHANNELS, build_observations, plane_shape, quantise
from distpatrol.types import StepState
from distpatrol.env.rewards import paper_reward, reference_reward
from distpatrol.maps import Lake


@dataclass(frozen=True)
class StepOutput:
    """What one step of B lakes returns."""

    observations: np.ndarray
    """(B, N, C, H, W) uint8 observation planes after the step."""
    rewards: np.ndarray
    """(B, N) float32 rewards of the move (0 for agents that did not move)."""
    terminated: np.ndarray
    """(B, N) bool: the agent spent its distance budget on this step."""
    truncated: np.ndarray
    """(B, N) bool: the agent was stopped by the episode step limit on this step."""
    episode_done: np.ndarray
    """(B,) bool: the lake's episode ended on this step (no active agent left)."""
    metrics: dict[str, np.ndarray]
    """Per-lake (B,) metrics after the step: see distpatrol.env.metrics.step_metrics."""


class VecPatrolEnv:
    """B independent lakes with N agents each; every quantity is an array shaped (B, ...).

    One step: actions in (-1 = stay) -> moves along the 8-connected grid -> samples of every
    crossed cell read from the ground truth -> estimator update -> coverage N(v) -> rewards (Eq. 8,
    with the updated estimate) -> idleness (Eq. 1) -> ground truth advanced if dynamic -> observations.
    A lake whose agents have all stopped waits, unchanged, until `reset(index)`.
    """

    def __init__(self, cfg: EnvConfig, lake: Lake, ground_truth, estimator: Estimator, *, seed: int = 0):
        self.cfg = cfg
        self.lake = lake
        self.ground_truth = ground_truth
        self.estimator = estimator
        self.batch, self.n_agents = cfg.batch, cfg.n_agents
        self.mask = np.asarray(lake.mask, dtype=bool)
        self.height, self.width = self.mask.shape
        self.water_flat = np.flatnonzero(self.mask.ravel())
        self.water_cells = np.argwhere(self.mask)
        self.moves = build_move_table(self.mask, cfg.movement_length)
        self.start_cells = lattice_cells(self.moves, self.water_cells) if cfg.start_lattice else self.water_cells
        self.navigation = (self.mask * 255).astype(np.uint8)
        self._tau_map = (self.mask * cfg.tau).astype(np.float32)
        self.neighbourhood = build_neighbourhood(self.mask, cfg.kappa, cfg.coverage)
        self.channels = CHANNELS[cfg.observation]
        self.observation_shape = (len(self.channels), *plane_shape(cfg.observation, self.mask.shape))
        """(C, H, W) of one agent's observation planes."""
        self.max_steps = int(np.ceil(cfg.max_distance / cfg.movement_length)) * 2
        self.separation = max(cfg.start_separation, cfg.d_safe)
        self.fixed_starts = np.asarray(cfg.start_positions, dtype=np.int16).reshape(-1, 2)
        if len(self.fixed_starts):
            check_fixed_starts(self.mask, self.fixed_starts, cfg.d_safe, lake.name)
        self.seed = seed
        b, n, h, w = self.batch, self.n_agents, self.height, self.width
        self.positions = np.zeros((b, n, 2), dtype=np.int16)
        self.active = np.zeros((b, n), dtype=bool)
        self.distance = np.zeros((b, n), dtype=np.float64)
        self.idleness = np.zeros((b, h, w), dtype=np.float32)
        self.covered = np.zeros((b, h, w), dtype=bool)
        self.visited = np.zeros((b, h, w), dtype=bool)
        self.trail = np.full((b, n, cfg.trail_length, 2), -1, dtype=np.int16)
        self.steps = np.zeros(b, dtype=np.int64)
        self.episodes = np.zeros(b, dtype=np.int64)
        self.episode_seeds = np.zeros(b, dtype=np.uint64)
        self.returns = np.zeros((b, n), dtype=np.float64)
        self.stays = np.zeros(b, dtype=np.int64)
        self.redundancy = np.zeros((b, h, w), dtype=np.int64)
        """rho(v) of the last step: how many agents monitored each cell."""
        self._noise = [np.random.default_rng() for _ in range(b)]
        self.observations = np.zeros((b, n, *self.observation_shape), dtype=np.uint8)
        """The latest observations, as returned by reset() or step()."""

    # ------------------------------------------------------------------ episodes
    def episode_seed(self, lake: int, episode: int) -> int:
        """Seed of the `episode`-th episode of lake `lake` (deterministic in the env seed)."""
        return int(np.random.SeedSequence([self.seed, lake, episode]).generate_state(1, np.uint64)[0])

    def reset(self, index: np.ndarray | None = None, seeds: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes in lakes `index` (all by default); returns every lake's observations."""
        index = np.arange(self.batch) if index is None else np.asarray(index, dtype=np.int64)
        if seeds is None:
            seeds = np.array([self.episode_seed(int(b), int(self.episodes[b])) for b in index], dtype=np.uint64)
        seeds = np.asarray(seeds, dtype=np.uint64)
        if len(index) == 0:
            return self.observations
        self.ground_truth.reset(index, seeds)
        self.estimator.reset(index)
        for b, s in zip(index, seeds):
            rng = np.random.default_rng([int(s), 1])
            if len(self.fixed_starts):
                self.positions[b] = self.fixed_starts
            else:
                self.positions[b] = random_starts(
                    self.start_cells, self.n_agents, self.separation, rng, self.lake.name
                )
            self._noise[b] = np.random.default_rng([int(s), 2])
        self.episode_seeds[index] = seeds
        self.episodes[index] += 1
        self.active[index] = True
        self.distance[index] = 0.0
        self.idleness[index] = self.mask * np.float32(self.cfg.idleness_start)
        self.covered[index] = False
        self.visited[index] = False
        self.trail[index] = -1
        self.trail[index, :, -1] = self.positions[index]
        self.steps[index] = 0
        self.returns[index] = 0.0
        self.stays[index] = 0
        self._sample(index, self.positions[index, :, None, :], np.ones((len(index), self.n_agents, 1), bool))
        self._mark_covered(index)
        self.observations = self.observe()
        return self.observations

    # ------------------------------------------------------------------ acting
    def action_mask(self) -> np.ndarray:
        """(B, N, 8) bool: actions whose whole path stays in water (all False for inactive agents)."""
        pr, pc = self.positions[..., 0], self.positions[..., 1]
        return self.moves.complete[pr, pc] & self.active[..., None]

    def consensus(self, values: np.ndarray) -> Consensus:
        """Safe consensus over (B, N, 8) action values for the current positions."""
        cfg = self.cfg
        return safe_consensus(values, self.positions, self.active, self.moves, cfg.d_safe, cfg.consensus_whole_move)

    def step(self, actions: np.ndarray) -> StepOutput:
        """Move every active agent by its action (-1 = stay) and advance the lakes."""
        cfg = self.cfg
        actions = np.asarray(actions, dtype=np.int64)
        moving = self.active.copy()
        running = moving.any(axis=1)
        act = np.where(moving & (actions >= 0), actions, 0)
        goes = moving & (actions >= 0)
        pr, pc = self.positions[..., 0], self.positions[..., 1]
        landing = self.moves.landing[pr, pc, act]
        travelled = self.moves.travelled[pr, pc, act]
        crossed = self.moves.crossed[pr, pc, act]  # (B, N, L, 2)
        crossed_ok = self.moves.crossed_valid[pr, pc, act] & goes[..., None]
        self.positions = np.where(goes[..., None], landing, self.positions)
        self.distance += np.where(goes, travelled, 0.0)
        self.stays += (moving & ~goes).sum(axis=1)

        self._sample(np.arange(self.batch), crossed, crossed_ok)
        self._push_trail(crossed, crossed_ok)

        rho, cells, in_n = self._coverage(moving)
        self.redundancy = rho
        omega_hat = self.estimator.predict()
        if cfg.reward == "paper":
            rewards = paper_reward(self.idleness, omega_hat, cfg.omega0, rho, cells, in_n)
        else:
            rewards = reference_reward(self.idleness, omega_hat, cfg.omega0, cells, in_n)
        rewards = (rewards * cfg.reward_scale).astype(np.float32)
        monitored = rho > 0
        self.idleness += self._tau_map * running[:, None, None]  # Eq. 1: +tau where unvisited, water only
        np.minimum(self.idleness, cfg.w_max, out=self.idleness)
        self.idleness[monitored] = 0.0
        self.covered |= monitored

        self.steps += running
        spent = moving & (self.distance >= cfg.max_distance - 1e-6)
        limit = moving & ~spent & (self.steps >= self.max_steps)[:, None]
        self.active = moving & ~spent & ~limit
        self.returns += rewards
        if self.ground_truth.dynamic:
            self.ground_truth.step()
        metrics = step_metrics(self)
        done = running & ~self.active.any(axis=1)
        self.observations = self.observe()
        return StepOutput(self.observations, rewards, spent, limit, done, metrics)

    # ------------------------------------------------------------------ state
    def state(self) -> StepState:
        """The compact step state from which every observation is rebuilt."""
        return StepState(
            idleness=quantise(self.idleness, self.cfg.w_max),
            estimate=quantise(self.estimator.predict()),
            positions=self.positions.copy(),
            active=self.active.copy(),
            trail=self.trail.copy(),
        )

    def frame(self, lake: int = 0) -> np.ndarray:
        """RGB picture (uint8) of lake `lake`: true and estimated importance, idleness, the fleet and its trails."""
        return lake_frame(
            self.mask, self.ground_truth.field[lake], self.estimator.predict()[lake], self.idleness[lake],
            self.trail[lake], self.active[lake], self.cfg.w_max,
        )

    def observe(self) -> np.ndarray:
        """(B, N, C, H, W) uint8 observations of the current state."""
        return build_observations(self.state(), self.navigation, self.cfg.observation)

    # ------------------------------------------------------------------ internals
    def _coverage(self, moving: np.ndarray):
        """Per-cell redundancy rho (B, H, W) of the moving agents, their N(v) cells and validity."""
        off = self.neighbourhood.offsets
        pr = self.positions[..., 0].astype(np.int64)
        pc = self.positions[..., 1].astype(np.int64)
        in_n = self.neighbourhood.valid[pr, pc] & moving[..., None]  # (B, N, K)
        rows = np.clip(pr[..., None] + off[:, 0], 0, self.height - 1)
        cols = np.clip(pc[..., None] + off[:, 1], 0, self.width - 1)
        lake = np.arange(self.batch)[:, None, None]
        cells = (lake * self.height + rows) * self.width + cols  # flat (B*H*W) index, (B, N, K)
        rho = np.bincount(cells[in_n], minlength=self.batch * self.height * self.width)
        return rho.reshape(self.batch, self.height, self.width), cells, in_n

    def _mark_covered(self, index: np.ndarray) -> None:
        """Mark N(v) of every agent of lakes `index` as covered (used at reset)."""
        moving = np.zeros_like(self.active)
        moving[index] = True
        rho, _, _ = self._coverage(moving)
        self.covered |= rho > 0

    def _sample(self, index: np.ndarray, cells: np.ndarray, valid: np.ndarray) -> None:
        """Measure the ground truth at cells (len(index), N, L, 2) and feed the estimator, in time order."""
        n_l = cells.shape[1] * cells.shape[2]
        rows = np.zeros((self.batch, n_l), dtype=np.int64)
        cols = np.zeros((self.batch, n_l), dtype=np.int64)
        ok = np.zeros((self.batch, n_l), dtype=bool)
        # unit step i of every agent happens at the same time: order samples (L, N)
        rows[index] = cells[..., 0].transpose(0, 2, 1).reshape(len(index), n_l)
        cols[index] = cells[..., 1].transpose(0, 2, 1).reshape(len(index), n_l)
        ok[index] = valid.transpose(0, 2, 1).reshape(len(index), n_l)
        values = self.ground_truth.read(rows, cols)
        if self.cfg.measurement_noise > 0:
            noise = np.stack([g.normal(0.0, self.cfg.measurement_noise, n_l) for g in self._noise])
            values = np.clip(values + noise, 0.0, 1.0)
        self.estimator.update(rows, cols, values, ok)
        self.visited[np.nonzero(ok)[0], rows[ok], cols[ok]] = True

    def _push_trail(self, crossed: np.ndarray, valid: np.ndarray) -> None:
        """Append this step's waypoints to each agent's trail (newest last)."""
        for i in range(crossed.shape[2]):
            step_ok = valid[:, :, i]
            shifted = np.concatenate([self.trail[:, :, 1:], crossed[:, :, i : i + 1]], axis=2)
            self.trail = np.where(step_ok[..., None, None], shifted, self.trail)
