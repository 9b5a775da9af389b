"""Checkpoints: safetensors for the networks and optimizer, JSON for counters, schedule and RNG state, sealed.

A checkpoint is a sealed folder (distpatrol.sealed): complete when its manifest matches its files,
so a process killed at any moment leaves either the previous checkpoint or the new one.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load_file as load_arrays
from safetensors.numpy import save_file as save_arrays
from safetensors.torch import load_file, save_file

from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
from distpatrol.learner.learner import Learner
from distpatrol.learner.online_vae import OnlineVAE
from distpatrol.models.vae_checkpoint import save_vae
from distpatrol.sealed import MANIFEST_FILE, SealError, verify_sealed, write_sealed

TARGET_FILE = "target.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"
ARRAYS_FILE = "arrays.npz"
VAE_FILE = "vae.safetensors"
"""Online VAE training (vae.online): the VAE-UNet's weights, a file `load_vae` reads."""
VAE_OPTIMIZER_FILE = "vae_optimizer.safetensors"
VAE_EXAMPLES_FILE = "vae_examples.safetensors"
"""Online VAE training: the filled slots of the learner's example ring (its `received` count is in state.json)."""


class CheckpointError(SealError):
    """A checkpoint folder that is incomplete or altered; the message names the folder and the file."""


def save_checkpoint(
    folder: Path, learner: Learner, counters: dict, arrays: dict[str, np.ndarray] | None = None, vae: OnlineVAE | None = None,
) -> Path:
    """Write the learner, the loop's counters (and its `arrays`, e.g. worker states, and the online `vae`) to `folder`, atomically; returns it."""

    def fill(partial: Path) -> None:
        save_network(learner.online, partial / POLICY_FILE, layout=learner.layout)
        target = {k: v.detach().cpu().contiguous() for k, v in learner.target.state_dict().items()}
        save_file(target, str(partial / TARGET_FILE))
        tensors, groups = _flatten_optimizer(learner.optimizer.state_dict())
        save_file(tensors, str(partial / OPTIMIZER_FILE))
        state = {
            "updates": learner.updates,
            "version": learner.version,
            "target_copies": learner.target_copies,
            "next_copy_episode": learner.next_copy_episode,
            "param_groups": groups,
            "torch_rng": torch.get_rng_state().tolist(),
            "counters": counters,
        }
        if vae is not None:
            state["vae"] = _save_vae(partial, vae)
        (partial / STATE_FILE).write_text(json.dumps(state, indent=1))
        if arrays:
            np.savez(partial / ARRAYS_FILE, **arrays)

    return write_sealed(folder, fill)


def load_checkpoint_arrays(folder: Path) -> dict[str, np.ndarray]:
    """The arrays saved with a checkpoint (empty when it has none), read without pickle."""
    path = Path(folder) / ARRAYS_FILE
    if not path.is_file():
        return {}
    verify_checkpoint(folder)
    try:
        with np.load(path, allow_pickle=False) as saved:
            return {name: saved[name] for name in saved.files}
    except ValueError as error:
        raise CheckpointError(f"{path}: not plain arrays ({error})") from None


def verify_checkpoint(folder: Path) -> None:
    """Raise CheckpointError unless `folder` holds a manifest whose every file is present with its size and sha256."""
    try:
        verify_sealed(folder, (POLICY_FILE, TARGET_FILE, OPTIMIZER_FILE, STATE_FILE))
    except SealError as error:
        raise CheckpointError(f"{error}: the checkpoint cannot be used") from None


def load_checkpoint(folder: Path, learner: Learner, vae: OnlineVAE | None = None) -> dict:
    """Restore a learner (and the online `vae`, if the checkpoint has one) saved by save_checkpoint, after
    `verify_checkpoint`; returns the loop's counters."""
    verify_checkpoint(folder)
    state = json.loads((folder / STATE_FILE).read_text())
    device = learner.device
    learner.online.load_state_dict({k: v.to(device) for k, v in load_file(str(folder / POLICY_FILE)).items()})
    learner.target.load_state_dict({k: v.to(device) for k, v in load_file(str(folder / TARGET_FILE)).items()})
    learner.optimizer.load_state_dict(_unflatten_optimizer(load_file(str(folder / OPTIMIZER_FILE)), state["param_groups"]))
    _match_layouts(learner.optimizer)
    learner.updates = state["updates"]
    learner.version = state["version"]
    learner.target_copies = state["target_copies"]
    learner.next_copy_episode = state["next_copy_episode"]
    torch.set_rng_state(torch.tensor(state["torch_rng"], dtype=torch.uint8))
    if vae is not None and "vae" in state:
        _load_vae(folder, vae, state["vae"])
    return state["counters"]


def _save_vae(folder: Path, vae: OnlineVAE) -> dict:
    """Write the online VAE's weights, Adam moments and example ring; its counters, optimizer groups and RNG, for state.json."""
    save_vae(vae.update.model, folder / VAE_FILE, info={"online_updates": vae.updates, "version": vae.version})
    tensors, groups = _flatten_optimizer(vae.update.optimizer.state_dict())
    save_file(tensors, str(folder / VAE_OPTIMIZER_FILE))
    examples, received = vae.buffer.snapshot()
    save_arrays(examples, str(folder / VAE_EXAMPLES_FILE))
    return {"updates": vae.updates, "version": vae.version, "weights_published": vae.weights_published,
            "loss": vae.loss, "param_groups": groups, "rng": vae.rng.bit_generator.state, "examples_received": received}


def _load_vae(folder: Path, vae: OnlineVAE, state: dict) -> None:
    device = vae.update.device
    vae.update.model.load_state_dict({k: v.to(device) for k, v in load_file(str(folder / VAE_FILE)).items()})
    vae.update.optimizer.load_state_dict(_unflatten_optimizer(load_file(str(folder / VAE_OPTIMIZER_FILE)), state["param_groups"]))
    vae.updates, vae.version, vae.weights_published = state["updates"], state["version"], state["weights_published"]
    vae.loss = state["loss"]
    vae.rng.bit_generator.state = state["rng"]
    if "examples_received" in state:  # else a checkpoint from before the ring was kept: the ring starts empty
        _load_examples(folder / VAE_EXAMPLES_FILE, vae, state["examples_received"])


def _load_examples(path: Path, vae: OnlineVAE, received: int) -> None:
    """Refill the online VAE's example ring from `path`; CheckpointError naming the file if it is unreadable or does not fit."""
    try:
        vae.buffer.restore(load_arrays(str(path)), received)
    except (OSError, SafetensorError, ValueError) as error:
        raise CheckpointError(f"{path}: the VAE example ring cannot be restored ({error})") from None


def latest_checkpoint(run_dir: Path) -> Path:
    """The newest complete checkpoint of a run folder: `final` if complete, else the highest complete `episode_*`.

    Incomplete or altered folders (a write cut short, a changed file) are passed over.

    Raises:
        FileNotFoundError: naming the folder, when it holds no complete checkpoint.
    """
    folder = Path(run_dir) / "checkpoints"
    for candidate in [folder / "final", *sorted(folder.glob("episode_*"), reverse=True)]:
        try:
            verify_checkpoint(candidate)
        except CheckpointError:
            continue
        return candidate
    raise FileNotFoundError(f"no complete checkpoint in {folder} (expected final/ or episode_*/ with a matching {MANIFEST_FILE})")


def _flatten_optimizer(sd: dict) -> tuple[dict[str, torch.Tensor], list]:
    tensors = {}
    for index, slots in sd["state"].items():
        for name, value in slots.items():
            tensors[f"{index}.{name}"] = torch.as_tensor(value).detach().cpu().contiguous()
    return tensors, sd["param_groups"]


def _match_layouts(optimizer: torch.optim.Optimizer) -> None:
    """Lay each loaded moment out like its parameter (channels_last convolutions): the fused step pairs them by memory."""
    for group in optimizer.param_groups:
        for param in group["params"]:
            slots = optimizer.state.get(param, {})
            for name, value in slots.items():
                if torch.is_tensor(value) and value.shape == param.shape and value.stride() != param.stride():
                    slots[name] = torch.empty_like(param, dtype=value.dtype).copy_(value)


def _unflatten_optimizer(tensors: dict[str, torch.Tensor], groups: list) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        index, name = key.split(".", 1)
        state.setdefault(int(index), {})[name] = value
    for group in groups:  # JSON made the betas a list
        if isinstance(group.get("betas"), list):
            group["betas"] = tuple(group["betas"])
    return {"state": state, "param_groups": groups}
