"""VAE-UNet weights as safetensors files, with the width and training facts in the header."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import save_file

from distpatrol.errors import InputError
from distpatrol.models.vae_unet import VAEUNet
from distpatrol.models.weights_file import read_weights
from distpatrol.pretrained import resolve_weights

#: Marks a distpatrol VAE-UNet file (and its layout version) in the safetensors header.
FORMAT = "distpatrol-vae-unet/1"


def save_vae(model: VAEUNet, path: Path, *, info: dict | None = None) -> Path:
    """Write `model` with its width and `info` (JSON-serialisable facts: benchmark, map, epochs, losses).

    Written to a temporary file and renamed, so a reader never sees half a file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT, "width": str(model.width), "info": json.dumps(info or {})}
    tmp = path.with_name(path.name + ".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def load_vae(path: Path, device: str | torch.device = "cpu") -> tuple[VAEUNet, dict]:
    """The model in a file written by `save_vae`, in eval mode, with its `info`.

    Raises:
        MissingFileError: no file at `path` (a FileNotFoundError).
        InputError: not a VAE-UNet file, weights that do not fit its width (the message names the key), or a
            sealed folder (a checkpoint, a shipped model) whose manifest the file no longer matches.
    """
    path = resolve_weights(path, "vae")
    tensors, meta = read_weights(path, "VAE-UNet weights")
    if meta.get("format") != FORMAT:
        raise InputError(f"{path}: not a distpatrol VAE-UNet file (format {meta.get('format')!r}, expected {FORMAT!r})")
    model = VAEUNet(width=int(meta["width"]))
    expected = model.state_dict()
    for key in sorted(expected.keys() | tensors.keys()):
        if key not in tensors:
            raise InputError(f"{path}: missing tensor {key!r}")
        if key not in expected:
            raise InputError(f"{path}: unexpected tensor {key!r}")
        if tensors[key].shape != expected[key].shape:
            raise InputError(f"{path}: {key!r} has shape {tuple(tensors[key].shape)}, expected {tuple(expected[key].shape)}")
    model.load_state_dict(tensors)
    return model.to(device).eval(), json.loads(meta["info"])
