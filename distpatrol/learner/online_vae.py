"""OnlineVAE: the learner's online training of the workers' VAE-UNet estimator from the examples they send."""

from __future__ import annotations

import numpy as np
import torch

from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.schema import VAEConfig
from distpatrol.learner.vae_examples import ExampleBuffer
from distpatrol.models.vae_step import VAEUpdate
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys
from distpatrol.types import WeightsMsg


class OnlineVAE:
    """A VAEUpdate fed by `vae/examples/*` (vae.online): one Adam step per vae.online_every Q updates.

    Examples wait in an `ExampleBuffer` of vae.online_buffer; an update draws vae.online_batch of
    them once that many arrived. Every vae.weights_every updates the weights go out on
    `params/vae` with a new version (workers load only newer ones). `attach` connects it to the
    learner's transport, codec and drop counts.
    """

    def __init__(self, update: VAEUpdate, config: VAEConfig, *, height: int, width: int, seed: int = 0):
        self.update = update
        self.config = config
        self.buffer = ExampleBuffer(config.online_buffer, height, width)
        self.rng = np.random.default_rng(seed)
        self.updates = 0
        self.version = 0
        """Version of the last weights published (0: the initial ones, which the workers load from the file)."""
        self.weights_published = 0
        self.loss = float("nan")
        """Total loss (Eq. 12) of the last update."""
        self.codec: Codec | None = None
        self.drops: DropCounts | None = None
        self.publisher = None

    def attach(self, codec: Codec, keys: Keys, transport, drops: DropCounts) -> None:
        """Subscribe to every worker's examples and open the weights publisher."""
        self.codec, self.drops = codec, drops
        self.publisher = transport.publisher(keys.params("vae"))
        transport.subscribe(keys.vae_examples_all, self._on_examples)

    def _on_examples(self, key: str, payload: bytes) -> None:
        try:
            examples = self.codec.decode_vae_examples(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return
        self.buffer.add(examples.visited, examples.samples, examples.truth)

    def after_q_update(self, q_updates: int) -> bool:
        """One VAE update if `q_updates` is a multiple of vae.online_every and enough examples arrived; whether it ran."""
        cfg = self.config
        if q_updates % cfg.online_every or len(self.buffer) < cfg.online_batch:
            return False
        device = self.update.device
        obs, truth = (torch.from_numpy(a).to(device) for a in self.buffer.sample(cfg.online_batch, self.rng))
        self.loss = float(self.update.step(obs, truth).total)
        self.updates += 1
        if self.updates % cfg.weights_every == 0:
            self.publish()
        return True

    def publish(self) -> int:
        """Publish the weights with a new version; returns it."""
        self.version += 1
        msg = WeightsMsg(version=self.version, blob=weights_to_bytes(self.update.model))
        self.publisher.put(self.codec.encode_weights(msg, "vae"))
        self.weights_published += 1
        return self.version

    def stats(self) -> dict:
        """The vae_* counters of the learner's stats."""
        return {
            "vae_updates": self.updates, "vae_loss": self.loss, "vae_version": self.version,
            "vae_weights_published": self.weights_published, "vae_examples_received": self.buffer.received,
            "vae_examples_dropped": self.buffer.dropped,
        }
