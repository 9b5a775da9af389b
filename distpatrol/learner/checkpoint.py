"""Checkpoints: safetensors for the networks and optimizer, JSON for counters, schedule and RNG state, made atomic.

A checkpoint folder is complete when its manifest (the sha256 and size of every other file, written
last) matches its files. It is written in a temporary sibling folder, each file fsynced, then renamed
into place, so a process killed at any moment leaves either the previous checkpoint or the new one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
from distpatrol.learner.learner import Learner

TARGET_FILE = "target.safetensors"
OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "state.json"
MANIFEST_FILE = "manifest.json"
#: Prefix of the folders a checkpoint is written in before it is renamed into place.
_PARTIAL = ".partial-"


class CheckpointError(ValueError):
    """A checkpoint folder that is incomplete or altered; the message names the folder and the file."""


def save_checkpoint(folder: Path, learner: Learner, counters: dict) -> Path:
    """Write the learner and the loop's counters to `folder`, atomically (replacing one there); returns it."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    for stale in folder.parent.glob(f"{_PARTIAL}{folder.name}-*"):  # left by a writer killed mid-way (one learner writes)
        shutil.rmtree(stale, ignore_errors=True)
    partial = folder.with_name(f"{_PARTIAL}{folder.name}-{os.getpid()}")
    partial.mkdir()
    save_network(learner.online, partial / POLICY_FILE, layout=learner.layout)
    save_file({k: v.detach().cpu().contiguous() for k, v in learner.target.state_dict().items()}, str(partial / TARGET_FILE))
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
    (partial / STATE_FILE).write_text(json.dumps(state, indent=1))
    _seal(partial)
    if folder.exists():  # replace it: move the old one aside first (a folder cannot be renamed over)
        old = folder.with_name(f"{_PARTIAL}{folder.name}-{os.getpid()}-old")
        shutil.rmtree(old, ignore_errors=True)
        folder.rename(old)
        partial.rename(folder)
        shutil.rmtree(old)
    else:
        partial.rename(folder)
    _fsync(folder.parent)
    return folder


def verify_checkpoint(folder: Path) -> None:
    """Raise CheckpointError unless `folder` holds a manifest whose every file is present with its size and sha256."""
    folder = Path(folder)
    manifest = folder / MANIFEST_FILE
    if not manifest.is_file():
        raise CheckpointError(f"{folder}: no {MANIFEST_FILE}: the checkpoint is incomplete")
    try:
        files = json.loads(manifest.read_text())["files"]
    except (ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{manifest}: unreadable manifest ({exc})") from exc
    for name in (POLICY_FILE, TARGET_FILE, OPTIMIZER_FILE, STATE_FILE):
        if name not in files:
            raise CheckpointError(f"{manifest}: {name} is not listed")
    for name, entry in files.items():
        path = folder / name
        if not path.is_file():
            raise CheckpointError(f"{folder}: {name} is missing")
        if path.stat().st_size != entry["bytes"] or _sha256(path) != entry["sha256"]:
            raise CheckpointError(f"{path}: its size or sha256 differs from the manifest (truncated or altered)")


def load_checkpoint(folder: Path, learner: Learner) -> dict:
    """Restore a learner saved by save_checkpoint, after `verify_checkpoint`; returns the loop's counters."""
    verify_checkpoint(folder)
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


def _seal(folder: Path) -> None:
    """fsync every file of `folder`, then write and fsync the manifest that lists them."""
    files = {}
    for path in sorted(folder.iterdir()):
        _fsync(path)
        files[path.name] = {"bytes": path.stat().st_size, "sha256": _sha256(path)}
    manifest = folder / MANIFEST_FILE
    manifest.write_text(json.dumps({"files": files}, indent=1))
    _fsync(manifest)
    _fsync(folder)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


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
