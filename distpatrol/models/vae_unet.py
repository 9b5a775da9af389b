"""The VAE-UNet importance model (paper §4.7) and the estimator that runs it over B lakes."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from distpatrol.models.sample_map import SampleMap

#: Base width per preset; the UNet levels have width, 2x, 4x, 8x and 16x channels.
WIDTHS = {"small": 16, "paper": 32}
#: Input channels, in the authors' order (spec §4.4).
CHANNELS = ("visited", "samples")
#: The four poolings need map sides that are multiples of 2**4.
_MULTIPLE = 16


class Gaussian(NamedTuple):
    """A diagonal Gaussian per latent channel: mean and log-variance, (B, C) each."""

    mu: torch.Tensor
    logvar: torch.Tensor

    def sample(self, height: int, width: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """Noise maps (B, C, H, W): mu_c + sigma_c * eps, eps i.i.d. N(0, 1) per pixel, sigma = exp(logvar / 2)."""
        b, c = self.mu.shape
        eps = torch.randn(b, c, height, width, generator=generator, device=self.mu.device, dtype=self.mu.dtype)
        return self.mu[:, :, None, None] + torch.exp(0.5 * self.logvar)[:, :, None, None] * eps


class VAEOutput(NamedTuple):
    """A training pass: the prediction (B, H, W) from a posterior sample, and both Gaussians."""

    prediction: torch.Tensor
    prior: Gaussian
    posterior: Gaussian


def _double_conv(a: int, b: int) -> nn.Sequential:
    """[3x3 conv without bias, BatchNorm, LeakyReLU(0.01)] twice."""
    return nn.Sequential(
        nn.Conv2d(a, b, 3, padding=1, bias=False), nn.BatchNorm2d(b), nn.LeakyReLU(0.01),
        nn.Conv2d(b, b, 3, padding=1, bias=False), nn.BatchNorm2d(b), nn.LeakyReLU(0.01),
    )


class _Up(nn.Module):
    """2x2 stride-2 transposed conv halving the channels, concatenated after the skip, then a double conv."""

    def __init__(self, channels: int):
        super().__init__()
        self.up = nn.ConvTranspose2d(channels, channels // 2, 2, stride=2)
        self.conv = _double_conv(channels, channels // 2)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.conv(torch.cat([skip, self.up(x)], dim=1))


class GaussianEncoder(nn.Module):
    """Prior or posterior network: three [3x3 stride-2 conv, BN, LeakyReLU, 2x2 max-pool] blocks of
    width, 2x and 4x channels, global average pooling, and linear heads for mu and log-variance."""

    def __init__(self, in_channels: int, width: int, latent: int):
        super().__init__()
        layers: list[nn.Module] = []
        for out in (width, 2 * width, 4 * width):
            layers += [nn.Conv2d(in_channels, out, 3, stride=2, padding=1), nn.BatchNorm2d(out), nn.LeakyReLU(0.01),
                       nn.MaxPool2d(2, ceil_mode=True)]
            in_channels = out
        self.body = nn.Sequential(*layers, nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.mu = nn.Linear(in_channels, latent)
        self.logvar = nn.Linear(in_channels, latent)

    def forward(self, x: torch.Tensor) -> Gaussian:
        h = self.body(x)
        return Gaussian(self.mu(h), self.logvar(h))


class VAEUNet(nn.Module):
    """UNet with a prior and a posterior Gaussian encoder (paper §4.7, Fig. 4; spec §4.4).

    Input: observations (B, 2, H, W) float, the visit mask M^t and the sample map Y^t (the last
    value measured at each visited cell, 0 elsewhere), in the order of `CHANNELS`. The maps are
    zero-padded at the bottom and right to multiples of 16 and the features cropped back, so any
    size works (57 x 60 runs at 64 x 64). The UNet has an input double conv and 4 contracting
    (max-pool + double conv) and 4 expanding (transposed conv + skip concatenation + double conv)
    levels, widths ``width`` .. ``16 * width`` (the authors': 32 .. 512, ``WIDTHS["paper"]``;
    default 16 for CPUs). Each encoder gives ``width`` latent channels; the noise map
    `Gaussian.sample` of one of them is added to the last decoder features (``width`` channels)
    before the 1x1 head and sigmoid, so the output is in [0, 1]; it is multiplied by the water
    ``mask`` when one is given. Training samples the posterior (observation + ground truth);
    inference samples the prior (`imagine`).

    Examples:
        >>> net = VAEUNet(width=4)
        >>> mean = net.imagine(torch.zeros(2, 2, 57, 60), samples=3)
        >>> tuple(mean.shape), bool((mean >= 0).all() and (mean <= 1).all())
        ((2, 57, 60), True)
    """

    def __init__(self, width: int = WIDTHS["small"]):
        super().__init__()
        self.width = width
        c = len(CHANNELS)
        self.inc = _double_conv(c, width)
        self.downs = nn.ModuleList(
            nn.Sequential(nn.MaxPool2d(2), _double_conv(width * 2**i, width * 2 ** (i + 1))) for i in range(4)
        )
        self.ups = nn.ModuleList(_Up(width * 2 ** (4 - i)) for i in range(4))
        self.head = nn.Conv2d(width, 1, 1)
        self.prior_net = GaussianEncoder(c, width, width)
        self.posterior_net = GaussianEncoder(c + 1, width, width)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The last decoder feature map (B, width, H, W) of observations (B, 2, H, W)."""
        h, w = obs.shape[-2:]
        x = _pad(obs)
        skips = [self.inc(x)]
        for down in self.downs:
            skips.append(down(skips[-1]))
        x = skips.pop()
        for up in self.ups:
            x = up(x, skips.pop())
        return x[..., :h, :w]

    def prior(self, obs: torch.Tensor) -> Gaussian:
        """The prior Gaussian given the partial observation."""
        return self.prior_net(_pad(obs))

    def posterior(self, obs: torch.Tensor, truth: torch.Tensor) -> Gaussian:
        """The posterior Gaussian given the observation and the ground truth (B, H, W)."""
        return self.posterior_net(_pad(torch.cat([obs, truth[:, None]], dim=1)))

    def forward(self, obs: torch.Tensor, truth: torch.Tensor, mask: torch.Tensor | None = None) -> VAEOutput:
        """Training pass: the prediction from one posterior sample; the prior is returned for the KL."""
        feats = self.features(obs)
        posterior = self.posterior(obs, truth)
        z = posterior.sample(*feats.shape[-2:])
        return VAEOutput(self._head(feats + z, mask), self.prior(obs), posterior)

    def imagine(
        self,
        obs: torch.Tensor,
        samples: int = 1,
        mask: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """The mean (B, H, W) of `samples` prior samples.

        The head is a 1x1 conv, so the noise it is given at a pixel, N(mu_c, sigma_c^2) in each channel
        c, reaches its logit as one Gaussian, N(w . mu, sum_c w_c^2 sigma_c^2): a draw here is a
        (B, H, W) noise map through a sigmoid, distributed as the head of a (B, C, H, W) prior sample.
        """
        feats = self.features(obs)
        prior = self.prior(obs)
        w = self.head.weight[0, :, 0, 0]
        loc = self.head(feats)[:, 0] + (prior.mu @ w)[:, None, None]
        scale = (torch.exp(prior.logvar) @ w.square()).sqrt()[:, None, None]
        draws = torch.randn(samples, *loc.shape, generator=generator, device=loc.device, dtype=loc.dtype)
        mean = draws.mul_(scale).add_(loc).sigmoid_().mean(dim=0)
        return mean if mask is None else mean * mask

    def estimate(
        self,
        obs: torch.Tensor,
        samples: int = 1,
        mask: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        keep_measured: bool = False,
    ) -> torch.Tensor:
        """`imagine`'s mean; with `keep_measured`, each measured cell (obs channel 0) takes its measured value (channel 1)."""
        mean = self.imagine(obs, samples, mask, generator)
        return torch.where(obs[:, 0] > 0, obs[:, 1], mean) if keep_measured else mean

    def _head(self, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        out = torch.sigmoid(self.head(x))[:, 0]
        return out if mask is None else out * mask

    @property
    def n_params(self) -> int:
        """Trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


def _pad(x: torch.Tensor) -> torch.Tensor:
    """Zero-pad the last two axes at the end up to multiples of 16."""
    h, w = x.shape[-2:]
    return F.pad(x, (0, -w % _MULTIPLE, 0, -h % _MULTIPLE))


class VAEUNetEstimator:
    """A trained VAEUNet as the importance estimator of B lakes (paper §4.7, inference branch).

    It keeps each lake's visit mask and sample map (the latest value at each sampled water cell,
    the Myopic model with radius 0) in a `SampleMap` fed by `update`, the class that also builds the
    training data; `predict` runs the prior branch once over all B lakes under
    ``torch.inference_mode`` on the model's device, in eval mode (the model's mode is restored
    afterwards), and caches the map until the next `update` or `reset`. With
    ``samples=1`` (the authors' setting) each map is one prior draw; with more it is their mean.
    Measured cells keep the network's value, as the authors' (spec §4.4), unless ``keep_measured``:
    then they take their latest measured value. Land is 0. Inference runs channels-last (NHWC).

    Examples:
        >>> est = VAEUNetEstimator(VAEUNet(width=4), np.ones((20, 24), bool), batch=2)
        >>> est.update(np.array([[3], [5]]), np.array([[4], [6]]), np.array([[0.9], [0.1]]), np.ones((2, 1), bool))
        >>> est.predict().shape, est.predict().dtype
        ((2, 20, 24), dtype('float32'))
    """

    name = "vae_unet"

    def __init__(
        self, model: VAEUNet, mask: np.ndarray, batch: int, *, samples: int = 1, keep_measured: bool = False,
        seed: int = 0,
    ):
        self.model = model
        self.mask = np.asarray(mask, dtype=bool)
        self.batch = batch
        self.samples = samples
        self.keep_measured = keep_measured
        self.sample_map = SampleMap(self.mask, batch)
        """The visit mask and sample map fed to the network."""
        self._device = next(model.parameters()).device
        model.to(memory_format=torch.channels_last)  # NHWC convolutions: a fifth faster on CPU, the same weights
        self._mask = torch.tensor(self.mask, dtype=torch.float32, device=self._device)
        self._generator = torch.Generator(self._device).manual_seed(seed)
        self._estimate: np.ndarray | None = None

    @property
    def visited(self) -> np.ndarray:
        """(B, H, W) bool: the water cells sampled since each lake's last reset."""
        return self.sample_map.visited

    def reset(self, index: np.ndarray) -> None:
        """Forget the samples of the lakes in `index`."""
        self.sample_map.reset(index)
        self._estimate = None

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Add this step's samples, (B, K) arrays in time order along K."""
        self.sample_map.update(rows, cols, values, valid)
        self._estimate = None

    def invalidate(self) -> None:
        """Forget the cached estimate, after the model's weights changed."""
        self._estimate = None

    def observation(self) -> np.ndarray:
        """The network input (B, 2, H, W) float32: visit mask and sample map (`SampleMap.observation`)."""
        return self.sample_map.observation()

    def predict(self) -> np.ndarray:
        """The current estimate (B, H, W) float32; the same array until the next update or reset."""
        if self._estimate is None:
            training = self.model.training
            self.model.eval()
            try:
                with torch.inference_mode():
                    obs = torch.from_numpy(self.observation()).to(self._device, memory_format=torch.channels_last)
                    mean = self.model.estimate(obs, self.samples, self._mask, self._generator, self.keep_measured)
            finally:
                self.model.train(training)
            self._estimate = mean.cpu().numpy()
        return self._estimate
