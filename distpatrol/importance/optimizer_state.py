"""A torch optimizer's state without pickle: its tensors in a safetensors file, the rest in JSON."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from distpatrol.importance.files import write_json


def save_optimizer(optimizer: torch.optim.Optimizer, tensors: Path, meta: Path) -> None:
    """Write `optimizer.state_dict()`: per-parameter tensors to `tensors` as '<param>/<name>', the rest to `meta`."""
    state = optimizer.state_dict()
    arrays, scalars = {}, {}
    for param, values in state["state"].items():
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                arrays[f"{param}/{name}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(param), {})[name] = value
    tensors = Path(tensors)
    tmp = tensors.with_name(tensors.name + ".tmp")
    save_file(arrays, str(tmp))
    tmp.replace(tensors)
    write_json(meta, {"param_groups": state["param_groups"], "scalars": scalars})


def load_optimizer(optimizer: torch.optim.Optimizer, tensors: Path, meta: Path) -> None:
    """Restore a state written by `save_optimizer` into an optimizer over the same parameters."""
    info = json.loads(Path(meta).read_text())
    state: dict[int, dict] = {}
    for key, value in load_file(str(tensors)).items():
        param, name = key.split("/", 1)
        state.setdefault(int(param), {})[name] = value
    for param, values in info["scalars"].items():
        state.setdefault(int(param), {}).update(values)
    optimizer.load_state_dict({"state": state, "param_groups": info["param_groups"]})
