"""The VAE-UNet loss (paper Eq. 9-12): reconstruction MSE on water, KL(posterior || prior), perceptual MSE."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from distpatrol.models.vae_unet import Gaussian, VAEOutput

#: Loss weights (beta0, beta1, beta2) of the paper's Table 3, per benchmark.
PAPER_WEIGHTS = {"algae_bloom": (6.402, 4.561, 4.18), "shekel": (3.42, 1.84, 4.23)}
#: torchvision's VGG16 `features`: output channels of each 3x3 conv (each followed by a ReLU), "M" = 2x2 max-pool.
VGG16_LAYOUT = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")
#: Tapped `features` indices: the ReLUs after conv2_1, conv2_2, conv3_3 and conv4_2, the depths the
#: authors tap in VGG16-BN (spec §4.5).
VGG16_TAPS = (6, 8, 15, 20)
#: The fallback extractor: a small fixed-seed random conv stack on the 1-channel map.
RANDOM_CONV_LAYOUT = (16, "M", 32, "M", 64, "M", 64)
RANDOM_CONV_TAPS = (1, 4, 7, 10)
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class LossTerms(NamedTuple):
    """The weighted total and the three unweighted terms, scalar tensors."""

    total: torch.Tensor
    recon: torch.Tensor
    kl: torch.Tensor
    perceptual: torch.Tensor


def gaussian_kl(q: Gaussian, p: Gaussian) -> torch.Tensor:
    """Closed-form KL(q || p) of diagonal Gaussians, per element (B, C); variance = exp(logvar)."""
    return 0.5 * (p.logvar - q.logvar + (q.logvar.exp() + (q.mu - p.mu) ** 2) / p.logvar.exp() - 1.0)


def conv_stack(layout: tuple, in_channels: int) -> nn.Sequential:
    """3x3 padded convs, each followed by a ReLU, and 2x2 max-pools ("M"), in torchvision's VGG order."""
    layers: list[nn.Module] = []
    for item in layout:
        if item == "M":
            layers.append(nn.MaxPool2d(2, 2))
        else:
            layers += [nn.Conv2d(in_channels, item, 3, padding=1), nn.ReLU()]
            in_channels = item
    return nn.Sequential(*layers)


def load_vgg16_features(path: str | Path) -> nn.Sequential:
    """VGG16 `features` with the weights of a local torchvision-format state dict (nothing is downloaded).

    The file is read with ``torch.load(weights_only=True)``; it may be a whole ``vgg16`` state dict
    (its ``classifier.*`` keys are ignored) or just the ``features.N.weight/bias`` entries.

    Raises:
        TypeError: the file does not hold a dict.
        ValueError: the state dict is VGG16-BN, or a ``features.*`` key is missing, unexpected or
            of the wrong shape (the message names it).
    """
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise TypeError(f"{path}: expected a VGG16 state dict, got {type(state).__name__}")
    given = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    if any(k.endswith("running_mean") for k in given):
        raise ValueError(f"{path}: this is a VGG16-BN state dict; only plain VGG16 (torchvision vgg16) is supported")
    features = conv_stack(VGG16_LAYOUT, 3)
    expected = features.state_dict()
    missing = sorted(expected.keys() - given.keys())
    unexpected = sorted(given.keys() - expected.keys())
    if missing or unexpected:
        raise ValueError(
            f"{path}: not a VGG16 features state dict: missing {['features.' + k for k in missing]}, "
            f"unexpected {['features.' + k for k in unexpected]}"
        )
    for key, ref in expected.items():
        if given[key].shape != ref.shape:
            raise ValueError(f"{path}: features.{key} has shape {tuple(given[key].shape)}, VGG16 needs {tuple(ref.shape)}")
    features.load_state_dict(given)
    return features


def random_conv_features(seed: int = 0) -> nn.Sequential:
    """The fallback extractor: `RANDOM_CONV_LAYOUT` with Kaiming-normal weights drawn from `seed`, zero biases."""
    features = conv_stack(RANDOM_CONV_LAYOUT, 1)
    generator = torch.Generator().manual_seed(seed)
    for layer in features:
        if isinstance(layer, nn.Conv2d):
            nn.init.kaiming_normal_(layer.weight, nonlinearity="relu", generator=generator)
            nn.init.zeros_(layer.bias)
    return features


class FeatureExtractor(nn.Module):
    """A frozen conv stack that returns the feature maps at `taps` of (B, H, W) maps in [0, 1].

    ``name`` says which one it is: ``"vgg16:<path>"`` (the maps are replicated to 3 channels and
    ImageNet-normalised, as VGG16's weights expect) or ``"random_conv"`` (1 channel, as is).
    """

    def __init__(self, layers: nn.Sequential, taps: tuple[int, ...], name: str, imagenet: bool):
        super().__init__()
        self.layers = layers[: max(taps) + 1]
        self.taps = taps
        self.name = name
        self.imagenet = imagenet
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1))
        self.requires_grad_(False)

    @classmethod
    def from_spec(cls, spec: str) -> FeatureExtractor:
        """``"random_conv"`` or ``"vgg16:<path to a torchvision VGG16 state dict>"``."""
        if spec == "random_conv":
            return cls(random_conv_features(), RANDOM_CONV_TAPS, spec, imagenet=False)
        if spec.startswith("vgg16:"):
            return cls(load_vgg16_features(spec.removeprefix("vgg16:")), VGG16_TAPS, spec, imagenet=True)
        raise ValueError(f"unknown perceptual extractor {spec!r}; use 'random_conv', 'vgg16:<path>' or 'none'")

    def forward(self, maps: torch.Tensor) -> list[torch.Tensor]:
        x = maps[:, None]
        if self.imagenet:
            x = (x.expand(-1, 3, -1, -1) - self.mean) / self.std
        out = []
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i in self.taps:
                out.append(x)
        return out


class VAELoss(nn.Module):
    """L = beta0 * recon + beta1 * KL + beta2 * perceptual (paper Eq. 12).

    - recon (Eq. 9): MSE between prediction and ground truth over water cells only.
    - KL (Eq. 10): closed-form KL(posterior || prior) of the per-channel diagonal Gaussians, mean
      over batch and latent channels. One parameterisation throughout: the encoders give log-variances,
      the noise is drawn with sigma = exp(logvar / 2) and the KL uses variance = exp(logvar). (The
      authors' code builds the KL with sigma = exp(logvar), spec §4.5 and §9.10; not reproduced.)
      The order is the authors' and Kohl et al.'s; Eq. 10 writes the arguments the other way round.
    - perceptual (Eq. 11): sum over the tapped layers of the MSE between the feature maps of the
      masked prediction and of the masked ground truth, through a frozen extractor.

    ``perceptual`` picks the extractor: ``"vgg16:<path>"`` loads local VGG16 weights (the paper's
    choice; spec §4.5 used VGG16-BN without ImageNet normalisation, §9.10), ``"random_conv"`` (the
    default, needing no file) is a fixed-seed random conv stack, and ``"none"`` drops the term.
    `perceptual_name` records which one, so results can say it. The extractor belongs to the loss,
    not to the model, so model checkpoints do not carry it.

    Examples:
        >>> from distpatrol.models.vae_unet import VAEUNet
        >>> net, truth = VAEUNet(width=4), torch.rand(2, 20, 24)
        >>> loss = VAELoss(np.ones((20, 24), bool))
        >>> terms = loss(net(torch.zeros(2, 2, 20, 24), truth), truth)
        >>> loss.perceptual_name, terms.total.ndim
        ('random_conv', 0)
    """

    def __init__(
        self,
        mask: np.ndarray,
        *,
        recon_weight: float = 1.0,
        kl_weight: float = 1.0,
        perceptual_weight: float = 1.0,
        perceptual: str = "random_conv",
    ):
        super().__init__()
        self.register_buffer("mask", torch.tensor(np.asarray(mask, dtype=bool)))
        self.weights = (recon_weight, kl_weight, perceptual_weight)
        self.perceptual_name = perceptual
        self.extractor = None if perceptual == "none" else FeatureExtractor.from_spec(perceptual)

    def forward(self, out: VAEOutput, truth: torch.Tensor) -> LossTerms:
        """The loss of a training pass `out` against the ground truth (B, H, W)."""
        recon = ((out.prediction - truth) ** 2)[:, self.mask].mean()
        kl = gaussian_kl(out.posterior, out.prior).mean()
        perceptual = self.perceptual_loss(out.prediction, truth)
        b0, b1, b2 = self.weights
        return LossTerms(b0 * recon + b1 * kl + b2 * perceptual, recon, kl, perceptual)

    def perceptual_loss(self, prediction: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
        """Sum over the taps of the feature-map MSE of the masked maps; 0 without an extractor."""
        if self.extractor is None:
            return prediction.new_zeros(())
        water = self.mask.to(prediction.dtype)
        with torch.no_grad():
            target = self.extractor(truth * water)
        return sum(((a - b) ** 2).mean() for a, b in zip(self.extractor(prediction * water), target, strict=True))
