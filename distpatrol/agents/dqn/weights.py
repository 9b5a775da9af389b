"""Network weights as safetensors: files with the preset and input shape, and bytes for messages."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load, save, save_file

from distpatrol.agents.dqn.networks import DuelingQNetwork
from distpatrol.errors import InputError
from distpatrol.models.weights_file import read_weights

POLICY_FILE = "policy.safetensors"


def weights_to_bytes(net: torch.nn.Module) -> bytes:
    """The state dict as safetensors bytes (CPU tensors)."""
    return save({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()})


def load_weights_bytes(net: torch.nn.Module, blob: bytes) -> None:
    """Load safetensors bytes into `net` (strict)."""
    device = next(net.parameters()).device
    net.load_state_dict({k: v.to(device) for k, v in load(blob).items()})


def save_network(net: DuelingQNetwork, path: Path, *, layout: str, extra: dict | None = None) -> Path:
    """Write the network with its preset, input shape and observation layout in the header."""
    meta = {"preset": net.preset, "input_shape": json.dumps(list(net.input_shape)), "layout": layout}
    meta.update({k: json.dumps(v) for k, v in (extra or {}).items()})
    save_file({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}, str(path), metadata=meta)
    return path


def load_network(path: Path, device: torch.device) -> tuple[DuelingQNetwork, dict]:
    """Rebuild a network from a file written by save_network; returns it with its metadata."""
    tensors, meta = read_weights(path, "policy weights")
    if "preset" not in meta or "input_shape" not in meta:
        raise InputError(f"{path}: not a distpatrol policy file (missing preset/input_shape metadata)")
    channels, height, width = json.loads(meta["input_shape"])
    net = DuelingQNetwork(channels, height, width, meta["preset"]).to(device)
    net.load_state_dict(tensors)
    net.eval()
    return net, meta
