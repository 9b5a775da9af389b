"""Learner: double DQN (paper Eq. 4) with a dueling head, IS-weighted loss and new priorities."""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from distpatrol.agents.dqn.networks import DuelingQNetwork, resolve_device
from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.schema import LearnerConfig
from distpatrol.env.observations import build_agent_observations
from distpatrol.types import Sample, WeightsMsg


class Learner:
    """Owns the online and target networks and the optimizer; one `step(sample)` is one update.

    Usage::

        metrics, priorities = learner.step(sample)      # a replay Sample
        replay.update_priorities(sample.info.index, sample.info.generation, priorities)
        learner.on_episodes(total_episodes)             # hard target copies counted in episodes
        msg = learner.get_weights()                     # WeightsMsg for the workers
    """

    def __init__(
        self, *, config: LearnerConfig, preset: str, input_shape: tuple[int, int, int], navigation: np.ndarray,
        layout: str, seed: int = 0,
    ):
        self.config = config
        self.device = resolve_device(config.device)
        if self.device.type == "cpu":
            torch.set_num_threads(config.threads)
        torch.manual_seed(seed)
        # channels-last convolutions train about a third faster on CPU
        self.memory_format = torch.channels_last if self.device.type == "cpu" else torch.contiguous_format
        self.online = DuelingQNetwork(*input_shape, preset=preset).to(self.device, memory_format=self.memory_format)
        self.target = copy.deepcopy(self.online).requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr, fused=True)
        self.navigation = navigation
        self.layout = layout
        self.updates = 0
        self.version = 0
        self.target_copies = 0
        self.next_copy_episode = config.target_period

    def planes(self, state, agents: np.ndarray) -> torch.Tensor:
        """Rebuild the sampled agents' observation planes on the learner's device, as floats in [0, 1]."""
        raw = torch.from_numpy(build_agent_observations(state, agents, self.navigation, self.layout))
        return raw.to(self.device).contiguous(memory_format=self.memory_format).float().mul_(1.0 / 255.0)

    def step(self, sample: Sample) -> tuple[dict[str, float], np.ndarray]:
        """One double-DQN update; returns metrics and the new priorities of the sampled transitions."""
        cfg = self.config
        obs = self.planes(sample.state, sample.agent)
        nxt = self.planes(sample.next_state, sample.agent)
        # copies: decoded samples are read-only views of the received message
        action = torch.tensor(sample.action, dtype=torch.int64, device=self.device)
        reward = torch.tensor(sample.reward, dtype=torch.float32, device=self.device)
        discount = torch.tensor(sample.discount, dtype=torch.float32, device=self.device)
        weight = torch.tensor(sample.info.weight, dtype=torch.float32, device=self.device)
        q = self.online(obs).gather(1, action[:, None]).squeeze(1)
        with torch.no_grad():
            best = self.online(nxt).argmax(dim=1, keepdim=True)
            target = reward + discount * self.target(nxt).gather(1, best).squeeze(1)
        delta = target - q
        if cfg.loss == "mse":
            loss = (weight * delta.pow(2)).mean()
        else:
            loss = (weight * F.smooth_l1_loss(q, target, reduction="none")).mean()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = (
            float(torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip)) if cfg.grad_clip else float("nan")
        )
        self.optimizer.step()
        self.updates += 1
        self._maybe_update_target()
        td = delta.detach().abs()
        priorities = (td if cfg.priority == "abs" else td.pow(2)).cpu().numpy().astype(np.float64)
        metrics = {"loss": float(loss.detach()), "q_mean": float(q.detach().mean()), "td_abs": float(td.mean())}
        if cfg.grad_clip:
            metrics["grad_norm"] = grad_norm
        return metrics, priorities

    def on_episodes(self, total_episodes: int) -> None:
        """Hard-copy the target every target_period training episodes (the paper: 500)."""
        if self.config.target_update == "hard" and self.config.target_unit == "episodes":
            while total_episodes >= self.next_copy_episode:
                self._copy_target()
                self.next_copy_episode += self.config.target_period

    def start_from(self, net: torch.nn.Module) -> None:
        """Begin from `net`'s weights (fine-tuning): the online and the target network both take them."""
        weights = net.state_dict()
        self.online.load_state_dict(weights)
        self.target.load_state_dict(weights)

    def get_weights(self) -> WeightsMsg:
        """The online weights with a new version number."""
        self.version += 1
        return WeightsMsg(version=self.version, blob=weights_to_bytes(self.online))

    def _maybe_update_target(self) -> None:
        cfg = self.config
        if cfg.target_update == "soft":
            with torch.no_grad():
                for t, o in zip(self.target.parameters(), self.online.parameters()):
                    t.lerp_(o, cfg.target_tau)
        elif cfg.target_unit == "updates" and self.updates % cfg.target_period == 0:
            self._copy_target()

    def _copy_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())
        self.target_copies += 1
