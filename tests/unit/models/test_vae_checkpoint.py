"""VAE-UNet files: round trip with their facts, atomic write, and clear refusals of other files."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import save_file

from distpatrol.models.vae_checkpoint import load_vae, save_vae
from distpatrol.models.vae_unet import VAEUNet


def test_round_trip_keeps_weights_width_and_info(tmp_path):
    torch.manual_seed(0)
    model = VAEUNet(width=4)
    path = save_vae(model, tmp_path / "best" / "vae.safetensors", info={"benchmark": "shekel", "epoch": 3})
    loaded, info = load_vae(path)
    assert info == {"benchmark": "shekel", "epoch": 3} and loaded.width == 4 and not loaded.training
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    assert not list(path.parent.glob("*.tmp"))


def test_other_files_are_refused_with_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError, match="no VAE-UNet weights"):
        load_vae(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="not a safetensors file"):
        load_vae(tmp_path / "junk.safetensors")
    save_file({"w": torch.zeros(1)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(ValueError, match="not a distpatrol VAE-UNet file"):
        load_vae(tmp_path / "other.safetensors")
    state = VAEUNet(width=4).state_dict()
    state["head.weight"] = torch.zeros(1, 5, 1, 1)
    save_file(dict(state), str(tmp_path / "bad.safetensors"), metadata={"format": "distpatrol-vae-unet/1", "width": "4", "info": "{}"})
    with pytest.raises(ValueError, match="'head.weight' has shape"):
        load_vae(tmp_path / "bad.safetensors")
    del state["head.weight"]
    save_file(dict(state), str(tmp_path / "short.safetensors"), metadata={"format": "distpatrol-vae-unet/1", "width": "4", "info": "{}"})
    with pytest.raises(ValueError, match="missing tensor 'head.weight'"):
        load_vae(tmp_path / "short.safetensors")
