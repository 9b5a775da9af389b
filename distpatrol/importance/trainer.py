"""The VAE-UNet's training loop: Adam on Eq. 12 over a dataset split, validation MSE through the prior branch."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from distpatrol.config.schema import EnvConfig, VAEConfig
from distpatrol.importance.dataset import DatasetError, DatasetSpec
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.importance.missions import BENCHMARKS
from distpatrol.models.registry import estimator_options
from distpatrol.models.vae_loss import PAPER_WEIGHTS
from distpatrol.models.vae_step import VAEUpdate
from distpatrol.models.vae_unet import VAEUNet

#: Adam learning rates of the paper's Table 3, per benchmark (WQP = shekel).
PAPER_LR = {"algae_bloom": 2.8e-3, "shekel": 1.4e-3}


@dataclass(frozen=True)
class VAEHyper:
    """The tuned quantities of Table 3: the learning rate and the loss weights (beta0, beta1, beta2) of Eq. 12."""

    lr: float
    recon_weight: float
    kl_weight: float
    perceptual_weight: float

    @property
    def weights(self) -> tuple[float, float, float]:
        """(beta0, beta1, beta2) of Eq. 12."""
        return self.recon_weight, self.kl_weight, self.perceptual_weight

    @classmethod
    def resolve(cls, vae: VAEConfig, benchmark: str) -> VAEHyper:
        """The config's values, each null one taken from Table 3 for `benchmark` (a dynamic algae bloom uses the static one's)."""
        base = BENCHMARKS[benchmark][0]
        b0, b1, b2 = PAPER_WEIGHTS[base]
        return cls(_given(vae.lr, PAPER_LR[base]), _given(vae.recon_weight, b0), _given(vae.kl_weight, b1),
                   _given(vae.perceptual_weight, b2))


def pick_device(name: str) -> torch.device:
    """'auto' (CUDA when present), 'cpu' or 'cuda'."""
    return torch.device("cuda" if name == "auto" and torch.cuda.is_available() else "cpu" if name == "auto" else name)


class VAETrainer:
    """A VAE-UNet, its loss and Adam, over a training and a validation split of one dataset.

    Each epoch visits every training sample once in an order drawn from (seed, epoch), with the
    posterior noise seeded the same way, so an epoch is reproducible whether or not the run was
    resumed. A last batch of one sample is skipped (BatchNorm needs two). `validate` scores the
    estimate the workers use (`samples` prior draws, measured values kept with `keep_measured`), in eval
    mode with a fixed noise seed.
    """

    def __init__(
        self,
        *,
        model: VAEUNet,
        hyper: VAEHyper,
        perceptual: str,
        train: DatasetSplit,
        val: DatasetSplit,
        batch_size: int,
        seed: int,
        device: torch.device,
        samples: int = 1,
        keep_measured: bool = False,
        schedule: str = "constant",
        epochs: int = 1,
    ):
        if len(val) == 0:
            raise DatasetError("the dataset has no validation ground truths; make one with --val >= 1")
        self.update = VAEUpdate(model, train.mask, lr=hyper.lr, weights=hyper.weights, perceptual=perceptual, device=device)
        self.model, self.loss, self.optimizer = self.update.model, self.update.loss, self.update.optimizer
        self.hyper = hyper
        self.train, self.val = train, val
        self.batch_size = batch_size
        self.seed = seed
        self.device = device
        self.samples, self.keep_measured = samples, keep_measured
        """The estimate that `validate` and `predict` score: the workers' (`VAEUNet.estimate`)."""
        self.schedule, self.epochs = schedule, epochs
        """The learning rate's schedule over `epochs` epochs (`lr_factor`)."""
        self._mask = self.update.mask

    def train_epoch(self, epoch: int, on_batch: Callable[[int, float], None] | None = None) -> dict[str, float]:
        """One pass over the training split; the sample-weighted mean of each loss term, its first learning rate,
        samples and seconds.

        Each batch is made at the schedule's learning rate for where it falls in the run (`lr_factor`).
        `on_batch(samples so far, batch loss)` is called after every update.
        """
        t0 = time.perf_counter()
        self.model.train()
        order = np.random.default_rng([self.seed, epoch]).permutation(len(self.train))
        torch.manual_seed(int(np.random.SeedSequence([self.seed, epoch]).generate_state(1)[0]))
        sums, seen, first_lr = np.zeros(4), 0, None
        for start in range(0, len(order), self.batch_size):
            index = order[start : start + self.batch_size]
            if len(index) < 2:
                continue
            lr = self.hyper.lr * lr_factor(self.schedule, (epoch - 1 + start / len(order)) / self.epochs)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            first_lr = lr if first_lr is None else first_lr
            obs, truth = (torch.from_numpy(a).to(self.device) for a in self.train.batch(index))
            terms = self.update.step(obs, truth)
            sums += len(index) * np.array([t.item() for t in terms])
            seen += len(index)
            if on_batch is not None:
                on_batch(seen, float(terms.total.item()))
        means = sums / max(seen, 1)
        return {"loss": means[0], "recon": means[1], "kl": means[2], "perceptual": means[3], "lr": first_lr,
                "samples": seen, "seconds": time.perf_counter() - t0}

    def predict(self, obs: np.ndarray, generator_seed: int | None = None) -> np.ndarray:
        """The estimate (n, H, W) of observations (n, 2, H, W) that `validate` scores, in eval mode, masked to water."""
        generator = torch.Generator(self.device).manual_seed(self.seed if generator_seed is None else generator_seed)
        training = self.model.training
        self.model.eval()
        try:
            with torch.inference_mode():
                mean = self.model.estimate(torch.from_numpy(obs).to(self.device), self.samples, self._mask, generator,
                                              self.keep_measured)
        finally:
            self.model.train(training)
        return mean.cpu().numpy()

    def validate(self) -> float:
        """MSE over the water cells of every validation sample, of the workers' estimate (fixed noise seed)."""
        generator = torch.Generator(self.device).manual_seed(self.seed)
        water = torch.from_numpy(self.val.mask).to(self.device)
        total, count = 0.0, 0
        self.model.eval()
        with torch.inference_mode():
            for start in range(0, len(self.val), self.batch_size):
                obs, truth = (torch.from_numpy(a).to(self.device)
                              for a in self.val.batch(np.arange(start, min(start + self.batch_size, len(self.val)))))
                mean = self.model.estimate(obs, self.samples, self._mask, generator, self.keep_measured)
                total += float(((mean - truth) ** 2)[:, water].sum())
                count += len(obs) * int(water.sum())
        self.model.train()
        return total / count


def validation_estimate(env: EnvConfig, train: DatasetSplit) -> dict[str, Any]:
    """`VAETrainer`'s samples and keep_measured: the run's env settings, measured values kept only where the
    dataset's are exact and static (`estimator_options`)."""
    data = DatasetSpec.from_settings(train.manifest["settings"]).env
    options = estimator_options(dataclasses.replace(env, dynamic=data.dynamic, measurement_noise=data.measurement_noise))
    return {"samples": options["vae_samples"], "keep_measured": options["vae_keep_measured"]}


def lr_factor(schedule: str, progress: float) -> float:
    """The learning rate's multiple at `progress` (the fraction of the run's batches made, in [0, 1]):
    1 for "constant", (1 + cos(pi * progress)) / 2 for "cosine" (1 at the start, 0 at the end).

    Examples:
        >>> lr_factor("cosine", 0.0), lr_factor("cosine", 0.5), round(lr_factor("cosine", 1.0), 12), lr_factor("constant", 0.7)
        (1.0, 0.5, 0.0, 1.0)
    """
    if schedule == "constant":
        return 1.0
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * min(max(progress, 0.0), 1.0)))
    raise ValueError(f"unknown learning-rate schedule {schedule!r}; use 'cosine' or 'constant'")


def _given(value: float | None, default: float) -> float:
    return default if value is None else value
