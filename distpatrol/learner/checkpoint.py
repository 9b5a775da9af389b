"""Checkpoints: safetensors for the networks and optimizer, JSON for counters, schedule and RNG state."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
from distpatrol.learner.learner import Learner

TARGET_FILE = "target.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"


def save_checkpoint(folder: Path, learner: Learner, counters: dict) -> Path:
    """Write the learner and the loop's counters to `folder` (created); returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    save_network(learner.online, folder / POLICY_FILE, layout=learner.layout)
    save_file({k: v.detach().cpu().contiguous() for k, v in learner.target.state_dict().items()}, str(folder / TARGET_FILE))
    tensors, groups = _flatten_optimizer(learner.optimizer.state_dict())
    save_file(tensors, str(folder / OPTIMIZER_FILE))
    state = {
        "updates": learner.updates,
        "version": learner.version,
        "target_copies": learner.target_copies,
        "next_copy_episode": learner.next_copy_episode,
        "param_groups": groups,
        "torch_rng": torch.get_rng_state().tolist(),
        "counters": counters,
    }
    (folder / STATE_FILE).write_text(json.dumps(state, indent=1))
    return folder


def load_checkpoint(folder: Path, learner: Learner) -> dict:
    """Restore a learner saved by save_checkpoint; returns the loop's counters."""
    state = json.loads((folder / STATE_FILE).read_text())
    device = learner.device
    learner.online.load_state_dict({k: v.to(device) for k, v in load_file(str(folder / POLICY_FILE)).items()})
    learner.target.load_state_dict({k: v.to(device) for k, v in load_file(str(folder / TARGET_FILE)).items()})
    learner.optimizer.load_state_dict(_unflatten_optimizer(load_file(str(folder / OPTIMIZER_FILE)), state["param_groups"]))
    learner.updates = state["updates"]
    learner.version = state["version"]
    learner.target_copies = state["target_copies"]
    learner.next_copy_episode = state["next_copy_episode"]
    torch.set_rng_state(torch.tensor(state["torch_rng"], dtype=torch.uint8))
    return state["counters"]


def latest_checkpoint(run_dir: Path) -> Path:
    """The newest checkpoint of a run folder: `final` if present, else the highest `episode_*`.

    Raises:
        FileNotFoundError: naming the folder, when it holds no checkpoint.
    """
    folder = Path(run_dir) / "checkpoints"
    found = sorted(p for p in folder.glob("episode_*") if (p / STATE_FILE).is_file())
    if (folder / "final" / STATE_FILE).is_file():
        return folder / "final"
    if not found:
        raise FileNotFoundError(f"no checkpoint in {folder} (expected final/ or episode_*/ with {STATE_FILE})")
    return found[-1]


def _flatten_optimizer(sd: dict) -> tuple[dict[str, torch.Tensor], list]:
    tensors = {}
    for index, slots in sd["state"].items():
        for name, value in slots.items():
            tensors[f"{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
    return tensors, sd["param_groups"]


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], groups: list) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    return {"state": state, "param_groups": groups}
