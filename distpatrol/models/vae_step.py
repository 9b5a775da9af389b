"""One Adam update of the VAE-UNet on a batch (Eq. 12): what offline and online training share."""

from __future__ import annotations

import numpy as np
import torch

from distpatrol.models.vae_loss import LossTerms, VAELoss
from distpatrol.models.vae_unet import VAEUNet


class VAEUpdate:
    """A VAEUNet on `device`, its loss over the water `mask` and Adam at `lr`; `step` is one update.

    ``weights`` are (beta0, beta1, beta2) of Eq. 12; ``perceptual`` picks the loss's extractor (`VAELoss`).
    """

    def __init__(
        self, model: VAEUNet, mask: np.ndarray, *, lr: float, weights: tuple[float, float, float], perceptual: str,
        device: torch.device,
    ):
        self.device = device
        self.model = model.to(device)
        recon, kl, perceptual_weight = weights
        self.loss = VAELoss(mask, recon_weight=recon, kl_weight=kl, perceptual_weight=perceptual_weight,
                            perceptual=perceptual).to(device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=lr)
        self.mask = torch.tensor(np.asarray(mask, dtype=bool), dtype=torch.float32, device=device)
        """The water mask as floats on the device, for the model's output."""

    def step(self, obs: torch.Tensor, truth: torch.Tensor) -> LossTerms:
        """One update, in train mode, on observations (B, 2, H, W) and ground truths (B, H, W), B >= 2 (BatchNorm); the terms."""
        self.model.train()
        terms = self.loss(self.model(obs, truth, self.mask), truth)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        self.optimizer.step()
        return LossTerms(*(t.detach() for t in terms))
