"""The dueling Q-network (paper Eq. 7) in two presets: the published layers and a fast CPU one."""

from __future__ import annotations

import torch
from torch import nn

from distpatrol.env.moves import N_ACTIONS

PRESETS = ("fast", "paper")
#: (out channels, kernel, stride) of each convolution, per preset.
CONVS = {"paper": ((16, 3, 1), (32, 3, 1), (64, 3, 1)), "fast": ((16, 4, 4), (32, 3, 2), (32, 3, 1))}


class DuelingQNetwork(nn.Module):
    """Conv encoder, linear trunk and dueling heads: Q = V + A - mean(A).

    `paper` follows the authors' code (spec §5.1): three 3x3 stride-1 convolutions (16, 32, 64),
    a 1024-unit linear layer without activation, three 256-unit ReLU layers, and 64-unit heads;
    about 180 M parameters at 57 x 60. `fast` is strided: a 4x4 stride-4 patch convolution (16),
    a 3x3 stride-2 (32) and a 3x3 stride-1 (32) one, then the same 256-unit trunk and heads:
    about 0.34 M parameters, the CPU default. Input: uint8 planes (B, C, H, W).
    """

    def __init__(self, in_channels: int, height: int, width: int, preset: str = "fast", n_actions: int = N_ACTIONS):
        super().__init__()
        if preset not in PRESETS:
            raise ValueError(f"unknown network preset {preset!r}; known: {', '.join(PRESETS)}")
        self.preset = preset
        self.input_shape = (in_channels, height, width)
        convs = CONVS[preset]
        layers: list[nn.Module] = []
        channels = in_channels
        for out, kernel, stride in convs:
            layers += [nn.Conv2d(channels, out, kernel_size=kernel, stride=stride), nn.ReLU()]
            channels = out
        self.encoder = nn.Sequential(*layers, nn.Flatten())
        smallest = 7 if preset == "paper" else 28
        if min(height, width) < smallest:
            raise ValueError(f"network preset {preset!r} needs a map of at least {smallest}x{smallest} cells, got {height}x{width}")
        with torch.no_grad():
            flat = self.encoder(torch.zeros(1, in_channels, height, width)).shape[1]
        trunk: list[nn.Module] = [nn.Linear(flat, 1024)] if preset == "paper" else []
        width_in = 1024 if preset == "paper" else flat
        for _ in range(3):
            trunk += [nn.Linear(width_in, 256), nn.ReLU()]
            width_in = 256
        self.trunk = nn.Sequential(*trunk)
        self.value = nn.Sequential(nn.Linear(256, 64), nn.ReLU(), nn.Linear(64, 1))
        self.advantage = nn.Sequential(nn.Linear(256, 64), nn.ReLU(), nn.Linear(64, n_actions))

    def forward(self, planes: torch.Tensor) -> torch.Tensor:
        """Q values (B, n_actions) of uint8 or float planes (B, C, H, W)."""
        x = planes.float() / 255.0 if planes.dtype == torch.uint8 else planes
        h = self.trunk(self.encoder(x))
        advantage = self.advantage(h)
        return self.value(h) + advantage - advantage.mean(dim=1, keepdim=True)

    @property
    def n_params(self) -> int:
        """Trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


def resolve_device(name: str) -> torch.device:
    """`auto` picks CUDA when available, else CPU; `cuda` without a GPU is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("learner.device is 'cuda' but no CUDA device is available; use 'auto' or 'cpu'")
    return torch.device(name)
