"""The epsilon-greedy safe-consensus policy of a shared Q-network (paper Algorithm 1, lines 8-13)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from distpatrol.agents.dqn.networks import DuelingQNetwork, resolve_device
from distpatrol.agents.dqn.weights import POLICY_FILE, load_network
from distpatrol.env.moves import N_ACTIONS
from distpatrol.errors import InputError, MissingFileError
from distpatrol.pretrained import resolve_weights


class QPolicy:
    """Every active agent of every lake: Q values from one batched forward pass, then safe consensus.

    With probability epsilon (per lake, drawn independently per agent and step) an agent's values
    are replaced by U(0, 1) draws, so random actions are safe too.
    """

    name = "dqn"

    def __init__(self, net: DuelingQNetwork, batch: int, *, device: torch.device, epsilon: float = 0.0, seed: int = 0):
        self.net = net
        self.device = device
        self.epsilon = np.full(batch, epsilon, dtype=np.float64)
        self.rng = np.random.default_rng(seed)
        self.version = 0

    @classmethod
    def from_checkpoint(cls, path: str | Path, env, device: str = "auto") -> QPolicy:
        """Greedy policy from a checkpoint folder, a run folder (its latest checkpoint) or a policy file."""
        dev = resolve_device(device)
        net, meta = load_network(find_policy_file(resolve_weights(path, "policy")), dev)
        expected = env.observation_shape
        if tuple(net.input_shape) != expected or meta.get("layout", env.cfg.observation) != env.cfg.observation:
            raise InputError(
                f"{path}: the network takes {meta.get('layout')} planes {tuple(net.input_shape)}, "
                f"but the environment makes {env.cfg.observation} planes {expected}"
            )
        policy = cls(net, env.batch, device=dev, epsilon=0.0)
        policy.name = f"dqn:{Path(path).name}"
        return policy

    def reset(self, index: np.ndarray) -> None:
        """Nothing is kept per episode."""

    def q_values(self, observations: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(B, N, 8) Q values of the active agents (0 elsewhere)."""
        values = np.zeros((*active.shape, N_ACTIONS), dtype=np.float32)
        if active.any():
            planes = torch.from_numpy(observations[active]).to(self.device)
            with torch.no_grad():
                values[active] = self.net(planes).float().cpu().numpy()
        return values

    def act(self, env) -> np.ndarray:
        """(B, N) safe actions for the env's current observations."""
        values = self.q_values(env.observations, env.active).astype(np.float64)
        explore = self.rng.random(env.active.shape) < self.epsilon[:, None]
        if explore.any():
            values[explore] = self.rng.random((int(explore.sum()), N_ACTIONS))
        return env.consensus(values).actions


def starting_network(spec: str, *, preset: str, input_shape: tuple[int, int, int], layout: str) -> DuelingQNetwork:
    """The network of agent.init_weights `spec`, on the CPU, checked to be the run's network (preset, planes, layout)."""
    try:
        net, meta = load_network(find_policy_file(resolve_weights(spec, "policy")), torch.device("cpu"))
    except MissingFileError as error:
        raise MissingFileError(f"agent.init_weights: {error}") from None
    found = (net.preset, tuple(net.input_shape), meta.get("layout", layout))
    if found != (preset, tuple(input_shape), layout):
        raise InputError(
            f"agent.init_weights: {spec} holds a {found[0]} network on {found[2]} planes {found[1]}; "
            f"this run trains a {preset} network on {layout} planes {tuple(input_shape)}"
        )
    return net


def find_policy_file(path: Path) -> Path:
    """The policy file of a checkpoint folder, of a run folder's latest checkpoint, or the file itself."""
    if path.is_file():
        return path
    if (path / POLICY_FILE).is_file():
        return path / POLICY_FILE
    # hidden folders are checkpoints still being written (or cut short): never read them
    found = (p for p in path.glob(f"**/{POLICY_FILE}") if not any(part.startswith(".") for part in p.relative_to(path).parts))
    candidates = sorted(found, key=lambda p: p.stat().st_mtime)
    if not candidates:
        raise MissingFileError(f"no {POLICY_FILE} under {path}")
    return candidates[-1]
