"""Settings every test process needs before anything imports Ray, and the fixtures several test folders share."""

from __future__ import annotations

import os

import pytest

# Ray reads this when it is first imported: 0 keeps every socket of an embedded Ray on 127.0.0.1,
# whichever test module happens to import ray first (distpatrol.launch.ray_backend sets it too).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

#: The lake of the tests that run a VAE-UNet estimator (small, so a width-2 VAE steps in milliseconds).
VAE_MAP = "random:7:32x32"


@pytest.fixture
def one_torch_thread():
    """Torch on one thread during the test: the tests' small models gain nothing from two, and tests share the cores."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def tiny_vae(tmp_path):
    """(VAE_MAP, the file of an untrained width-2 VAE-UNet saved for it, torch seed 0)."""
    import torch

    from distpatrol.maps import load_lake
    from distpatrol.models.vae_checkpoint import save_vae
    from distpatrol.models.vae_unet import VAEUNet

    torch.manual_seed(0)
    info = {"map_shape": list(load_lake(VAE_MAP).mask.shape)}
    return VAE_MAP, save_vae(VAEUNet(width=2), tmp_path / "vae.safetensors", info=info)
