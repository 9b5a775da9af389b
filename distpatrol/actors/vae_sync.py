"""VAESync: a worker's side of online VAE training, sending examples and loading the broadcast VAE weights."""

from __future__ import annotations

from distpatrol.agents.dqn.weights import load_weights_bytes
from distpatrol.models.vae_unet import VAEUNetEstimator
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys
from distpatrol.types import WeightsMsg


class VAESync:
    """Every `every` env steps, publish each lake's (visit mask, sample map, ground truth) on `vae/examples/<worker>`;
    load VAE weights from `params/vae` into the environment's estimator between steps, only versions newer than its own.

    Lakes with nothing sampled yet (just reset) send nothing. The estimator's starting weights
    (env.estimator_weights) are version 0.
    """

    def __init__(self, worker_id: int, env, codec: Codec, keys: Keys, transport, drops: DropCounts, *, every: int):
        if not isinstance(env.estimator, VAEUNetEstimator):
            raise TypeError(f"online VAE training needs a VAE-UNet estimator, the worker has {env.estimator.name!r}")
        self.worker_id = worker_id
        self.env = env
        self.estimator: VAEUNetEstimator = env.estimator
        self.codec = codec
        self.drops = drops
        self.every = every
        self.publisher = transport.publisher(keys.vae_examples(worker_id))
        transport.subscribe(keys.params("vae"), self._on_params)
        self._newest: WeightsMsg | None = None
        self.version = 0
        """Version of the VAE weights in use."""
        self.examples_sent = 0
        self.weights_applied = 0

    def _on_params(self, key: str, payload: bytes) -> None:
        try:
            net, msg = self.codec.decode_weights(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return
        if net != "vae":
            self.drops.add("value")
            return
        newest = self._newest
        if newest is None or msg.version > newest.version:
            self._newest = msg

    def apply_weights(self) -> bool:
        """Load the newest VAE weights received if they are newer than those in use."""
        msg = self._newest
        if msg is None or msg.version <= self.version:
            return False
        load_weights_bytes(self.estimator.model, msg.blob)
        self.estimator.invalidate()
        self.version = msg.version
        self.weights_applied += 1
        return True

    def after_step(self, env_steps: int) -> int:
        """Publish the lakes' examples if `env_steps` is a multiple of `every`; returns how many were sent."""
        if env_steps % self.every:
            return 0
        visited = self.estimator.visited
        lakes = visited.any(axis=(1, 2)).nonzero()[0]
        if not len(lakes):
            return 0
        samples = self.estimator.sample_map.predict()[lakes]
        truth = self.env.ground_truth.field[lakes]
        self.publisher.put(self.codec.encode_vae_examples(self.worker_id, visited[lakes], samples, truth))
        self.examples_sent += len(lakes)
        return len(lakes)

    def stats(self) -> dict:
        """The vae_* counters of the worker's stats."""
        return {"vae_version": self.version, "vae_weights_applied": self.weights_applied, "vae_examples_sent": self.examples_sent}
