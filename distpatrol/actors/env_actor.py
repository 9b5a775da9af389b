"""EnvActor: the env-worker role, an EnvWorker that publishes its StepBatches and applies published weights."""

from __future__ import annotations

import threading
import time

from distpatrol.actors.credit_gate import CreditGate
from distpatrol.actors.vae_sync import VAESync
from distpatrol.actors.worker import EnvWorker
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys
from distpatrol.types import StepBatch, WeightsMsg


class EnvActor:
    """Steps an EnvWorker and publishes every StepBatch on its transitions key.

    Weights arrive on `params/qnet` at any time (a transport thread keeps only the newest
    version); they are loaded between steps, never during one. Finished episodes queue up until
    `drain_episodes` takes them. `run` loops until `stop`; the local backend calls `step` instead.
    With `credits` (replay.samples_per_insert set), `run` steps only while the replay service's
    insert credits allow (CreditGate). With `vae_examples_every` (vae.online), it also sends VAE
    training examples and loads broadcast VAE weights between steps (`VAESync`).
    """

    def __init__(
        self, worker: EnvWorker, codec: Codec, keys: Keys, transport, *, credits: bool = False,
        vae_examples_every: int | None = None,
    ):
        self.worker = worker
        self.codec = codec
        self.publisher = transport.publisher(keys.transitions(worker.worker_id))
        transport.subscribe(keys.params("qnet"), self._on_params)
        self.gate = CreditGate(worker.worker_id) if credits else None
        if self.gate is not None:
            transport.subscribe(keys.credits, self._on_credits)
        self._newest: WeightsMsg | None = None
        self._episodes: list[dict] = []
        self._episodes_lock = threading.Lock()
        self._stop = threading.Event()
        self.drops = DropCounts()
        self.vae = None if vae_examples_every is None else VAESync(
            worker.worker_id, worker.env, codec, keys, transport, self.drops, every=vae_examples_every,
        )
        self.env_steps = 0
        self.episodes = 0
        self.messages_sent = 0
        self.bytes_sent = 0
        self.weights_applied = 0
        self.started = time.monotonic()

    def _on_params(self, key: str, payload: bytes) -> None:
        try:
            _, msg = self.codec.decode_weights(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return
        newest = self._newest
        if newest is None or msg.version > newest.version:
            self._newest = msg

    def _on_credits(self, key: str, payload: bytes) -> None:
        try:
            credits = self.codec.decode_credits(payload)
        except DecodeError as error:
            self.drops.add(error.reason)
            return
        self.gate.on_credits(credits)

    def apply_weights(self) -> bool:
        """Load the newest weights received if they are newer than the acting ones."""
        msg = self._newest
        if msg is not None and self.worker.set_weights(msg):
            self.weights_applied += 1
            return True
        return False

    def start(self) -> None:
        """Reset every lake and publish their initial states."""
        self.apply_weights()
        if self.vae is not None:
            self.vae.apply_weights()
        self._publish(self.worker.start())

    def step(self) -> list[dict]:
        """Apply newer weights, take one vectorized step and publish it (and VAE examples when due); returns the episodes it finished."""
        self.apply_weights()
        if self.vae is not None:
            self.vae.apply_weights()
        batches, finished = self.worker.step()
        for batch in batches:
            self._publish(batch)
        self.env_steps += 1
        if self.vae is not None:
            self.vae.after_step(self.env_steps)
        if finished:
            self.episodes += len(finished)
            with self._episodes_lock:
                self._episodes.extend(finished)
        return finished

    def run(self, max_steps: int | None = None) -> int:
        """Start, then step until `stop` (or `max_steps`), within the insert credits if gated; returns the steps taken."""
        self.start()
        steps = 0
        while not self._stop.is_set() and (max_steps is None or steps < max_steps):
            if self.gate is not None and not self.gate.wait(self._stop):
                break
            self.step()
            steps += 1
        return steps

    def stop(self) -> None:
        """Make `run` return after its current step."""
        self._stop.set()

    def counters(self) -> dict:
        """The worker's schedule position and RNG state, for checkpoints."""
        return self.worker.counters()

    def restore(self, counters: dict) -> None:
        """Continue a checkpointed worker (before `start`)."""
        self.worker.restore(counters)

    def drain_episodes(self) -> list[dict]:
        """The finished episodes not taken yet."""
        with self._episodes_lock:
            taken, self._episodes = self._episodes, []
        return taken

    def stats(self) -> dict:
        """Counters for progress lines and metrics."""
        env = self.worker.env
        elapsed = max(time.monotonic() - self.started, 1e-9)
        return {
            "worker": self.worker.worker_id,
            "env_steps": self.env_steps,
            "agent_steps": self.env_steps * env.batch * env.n_agents,
            "agent_steps_per_s": self.env_steps * env.batch * env.n_agents / elapsed,
            "episodes": self.episodes,
            "messages_sent": self.messages_sent,
            "bytes_sent": self.bytes_sent,
            "weights_applied": self.weights_applied,
            "policy_version": self.worker.version,
            "epsilon": float(self.worker.lake_epsilon.mean()),
            "dropped": dict(self.drops.counts),
            **({"credit_wait_s": self.gate.waited_s} if self.gate is not None else {}),
            **(self.vae.stats() if self.vae is not None else {}),
        }

    def _publish(self, batch: StepBatch) -> None:
        payload = self.codec.encode_step_batch(batch)
        if self.gate is not None:  # before the put: replay's credits may name it as soon as it is out
            self.gate.sent(batch.seq, int(batch.valid.sum()))
        self.publisher.put(payload)
        self.messages_sent += 1
        self.bytes_sent += len(payload)
