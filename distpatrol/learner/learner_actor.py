"""LearnerActor: the learner role, which pulls samples from the replay service, trains, and publishes priorities and weights."""

from __future__ import annotations

import hashlib
import queue
import threading
import time
from pathlib import Path

import numpy as np

from distpatrol.agents.dqn.schedules import beta_at
from distpatrol.agents.dqn.weights import weights_to_bytes
from distpatrol.config.schema import ReplayConfig
from distpatrol.learner.checkpoint import load_checkpoint, save_checkpoint
from distpatrol.learner.learner import Learner
from distpatrol.learner.online_vae import OnlineVAE
from distpatrol.metrics.histogram import Histogram
from distpatrol.replay.shards import draw
from distpatrol.transport.codec import Codec, DecodeError, DropCounts
from distpatrol.transport.keys import Keys
from distpatrol.types import Sample


#: The counters key of a sharded learner's batch-splitting RNG state in its checkpoints.
_SHARD_RNG = "shard_rng"


class LearnerActor:
    """A Learner behind the transport.

    Samples come from the replay service's queryable. With `prefetch` > 0 a thread keeps that many
    requests answered ahead (`run`), so an update never waits on one round trip; with 0 each
    `update` asks and waits (the local backend, deterministic). After each update the new
    priorities are published; every `weights_every` updates, the weights too. With `vae` (vae.online)
    it also trains the workers' VAE-UNet estimator between Q updates (`OnlineVAE`); a restored one
    re-broadcasts its weights with the next Q-network weights.

    With replay.shards K >= 2 it asks every shard for its status, splits the batch by their
    priority masses, asks each shard for its share and merges the shares with the IS weights of one
    buffer (`shards.draw`, its split seeded by `seed`); shards that do not answer, or are not ready
    (min_size, their rate limiter), sit the batch out. Each priority goes back to the shard its
    item came from.
    """

    #: Pause before asking again after a "not yet" reply.
    RETRY_S = 0.01

    def __init__(
        self, learner: Learner, codec: Codec, keys: Keys, transport, *, replay: ReplayConfig, total_episodes: int,
        weights_every: int, prefetch: int = 0, timeout_s: float = 5.0, vae: OnlineVAE | None = None, seed: int = 0,
    ):
        self.learner = learner
        self.codec = codec
        self.keys = keys
        self.transport = transport
        self.replay = replay
        self.total_episodes = total_episodes
        self.weights_every = weights_every
        self.timeout_s = timeout_s
        self.shard_keys = keys.replay_shards(replay.shards)
        """The replay keys of each shard (the run's own with one replay service)."""
        self.priorities = [transport.publisher(k.priorities) for k in self.shard_keys]
        self.rng = np.random.default_rng(seed)
        """Splits each batch across the replay shards (unused with one)."""
        self.weights = transport.publisher(keys.params("qnet"))
        self.prefetched: queue.Queue[tuple[Sample, np.ndarray]] = queue.Queue(maxsize=max(prefetch, 1))
        self.prefetch = prefetch
        self._stop = threading.Event()
        self.lock = threading.Lock()
        """Serialises updates with the driver's calls (target copies, checkpoints) on other threads."""
        self.drops = DropCounts()
        self.vae = vae
        self._vae_restored = False
        """A restored VAE whose weights go out with the next Q-network weights."""
        if vae is not None:
            vae.attach(codec, keys, transport, self.drops)
        self.episodes = 0
        self.request_id = 0
        self.weights_published = 0
        self.sample_wait_s = 0.0
        self.last_metrics: dict = {}
        self.loss_window: list[float] = []
        self.sample_age = float("nan")
        self.unreachable_since: float | None = None
        """When the replay service stopped answering sample requests (None: it answers)."""
        self.update_seconds = Histogram()
        """Wall time of each `train_on` (update, priorities and weights out)."""
        self.started = time.monotonic()

    # ------------------------------------------------------------------ control
    def set_episodes(self, episodes: int) -> None:
        """Training episodes finished so far: anneals beta and drives episode-counted target copies."""
        with self.lock:
            self.episodes = episodes
            self.learner.on_episodes(episodes)

    def publish_weights(self) -> int:
        """Publish the online weights with a new version; returns the version."""
        with self.lock:
            msg = self.learner.get_weights()
        self.weights.put(self.codec.encode_weights(msg, "qnet"))
        self.weights_published += 1
        if self._vae_restored:
            with self.lock:
                self.vae.publish()
            self._vae_restored = False
        return msg.version

    def save(self, folder: str, counters: dict, arrays: dict | None = None) -> str:
        """Checkpoint the learner and the driver's counters (and arrays, e.g. worker states) into `folder`; with
        replay shards, the state of the batch-splitting RNG goes with the counters."""
        if len(self.shard_keys) > 1:
            counters = {**counters, _SHARD_RNG: self.rng.bit_generator.state}
        with self.lock:
            return str(save_checkpoint(Path(folder), self.learner, counters, arrays, self.vae))

    def restore(self, folder: str, min_version: int = 0, min_vae_version: int = 0) -> dict:
        """Load a checkpoint; returns the driver's counters saved with it.

        `min_version` (`min_vae_version`): the newest Q-network (VAE) weights version published
        before (a learner restarted after a crash): versions go on from there, so workers and the
        driver take the restored weights.
        """
        with self.lock:
            counters = load_checkpoint(Path(folder), self.learner, self.vae)
            if _SHARD_RNG in counters:
                self.rng.bit_generator.state = counters.pop(_SHARD_RNG)
            self._continue_versions(min_version, min_vae_version)
            if self.vae is not None:
                self._vae_restored = self.vae.updates > 0
            return counters

    def continue_versions(self, min_version: int, min_vae_version: int = 0) -> None:
        """Number the weights on from the newest versions published before (a learner restarted with no checkpoint):
        workers load only versions newer than theirs."""
        with self.lock:
            self._continue_versions(min_version, min_vae_version)

    def _continue_versions(self, min_version: int, min_vae_version: int) -> None:
        self.learner.version = max(self.learner.version, int(min_version))
        if self.vae is not None:
            self.vae.version = max(self.vae.version, int(min_vae_version))

    def workers_restored(self, vae_versions: list[int]) -> None:
        """The workers were restored whole, holding these VAE versions: the restored VAE goes out again only if one
        holds another than the last this learner published (else they act on exactly the weights they had)."""
        if self.vae is not None:
            self._vae_restored = self.vae.updates > 0 and any(v != self.vae.version for v in vae_versions)

    def weights_digest(self) -> str:
        """sha256 of the online weights (safetensors bytes): equal digests, equal networks."""
        return hashlib.sha256(weights_to_bytes(self.learner.online)).hexdigest()

    def stop(self) -> None:
        """Make `run` and the prefetch thread return."""
        self._stop.set()

    # ------------------------------------------------------------------ training
    def update(self) -> dict | None:
        """One update on the next sample (None when the replay service has none to give yet)."""
        drawn = self._next_sample()
        if drawn is None:
            return None
        return self.train_on(*drawn)

    def train_on(self, sample: Sample, shard: np.ndarray) -> dict:
        """One double-DQN update on `sample`, then priorities (to `shard`, the shard of each item) and, every
        weights_every updates, weights out."""
        began = time.perf_counter()
        with self.lock:
            metrics, priorities = self.learner.step(sample)
            if self.vae is not None:
                self.vae.after_q_update(self.learner.updates)
        info = sample.info
        for k in np.unique(shard):
            mine = shard == k
            self.priorities[k].put(self.codec.encode_priorities(info.index[mine], info.generation[mine], priorities[mine]))
        self.sample_age = float(self.learner.version - np.mean(sample.version)) * self.weights_every
        if self.learner.updates % self.weights_every == 0:
            self.publish_weights()
        self.last_metrics = metrics
        self.loss_window.append(metrics["loss"])
        self.update_seconds.observe(time.perf_counter() - began)
        return metrics

    def run(self, max_updates: int | None = None) -> int:
        """Train until `stop` (or `max_updates`), prefetching samples on a thread; returns the updates done."""
        fetcher = threading.Thread(target=self._prefetch_loop, name="sample-prefetch", daemon=True)
        fetcher.start()
        done = 0
        try:
            while not self._stop.is_set() and (max_updates is None or done < max_updates):
                waited = time.monotonic()
                try:
                    drawn = self.prefetched.get(timeout=0.1)
                except queue.Empty:
                    self.sample_wait_s += time.monotonic() - waited
                    continue
                self.sample_wait_s += time.monotonic() - waited
                self.train_on(*drawn)
                done += 1
        finally:
            self._stop.set()
            fetcher.join(timeout=self.timeout_s + 1.0)
        return done

    def take_loss(self) -> float:
        """Mean loss since the last call (NaN when no update happened)."""
        window, self.loss_window = self.loss_window, []
        return float(np.mean(window)) if window else float("nan")

    def stats(self) -> dict:
        """Counters for progress lines and metrics."""
        elapsed = max(time.monotonic() - self.started, 1e-9)
        return {
            "updates": self.learner.updates,
            "updates_per_s": self.learner.updates / elapsed,
            "version": self.learner.version,
            "weights_published": self.weights_published,
            "loss": self.last_metrics.get("loss", float("nan")),
            "sample_age": self.sample_age,
            "sample_wait_s": self.sample_wait_s,
            "update_seconds": self.update_seconds.snapshot(),
            "target_copies": self.learner.target_copies,
            "replay_unreachable_s": time.monotonic() - since if (since := self.unreachable_since) is not None else 0.0,
            "dropped": dict(self.drops.counts),
            **(self.vae.stats() if self.vae is not None else {}),
        }

    # ------------------------------------------------------------------ samples
    def _request(self) -> tuple[Sample, np.ndarray] | None:
        """One batch and the shard of each item; None on "not yet", a timeout or a bad reply."""
        self.request_id += 1
        beta = beta_at(self.replay, self.episodes, self.total_episodes)
        batch = self.learner.config.batch_size
        if len(self.shard_keys) == 1:
            reply = self._ask(self.keys.sample, batch, beta)
            self._reached(reply is not None)
            sample = self._decode(self.codec.decode_sample, reply)
            return None if sample is None else (sample, np.zeros(len(sample.agent), dtype=np.int64))
        replies = [self._ask(keys.status, batch, beta) for keys in self.shard_keys]
        self._reached(any(reply is not None for reply in replies))
        statuses = [self._decode(self.codec.decode_status, reply) for reply in replies]

        def ask(shard: int, count: int) -> Sample | None:
            return self._decode(self.codec.decode_sample, self._ask(self.shard_keys[shard].sample, count, beta))

        return draw(statuses, batch, beta, self.rng, ask)

    def _ask(self, key: str, batch_size: int, beta: float) -> bytes | None:
        """The reply to a sample request on `key` (a sample or a status), or None after a timeout (counted)."""
        request = self.codec.encode_sample_request(batch_size, beta, self.request_id)
        reply = self.transport.request(key, request, self.timeout_s)
        if reply is None:
            self.drops.add("timeout")
        return reply

    def _decode(self, decode, reply: bytes | None):
        """What `decode` (decode_sample or decode_status) finds in `reply` after the request id; None for no reply or
        a bad one (counted)."""
        if reply is None:
            return None
        try:
            return decode(reply)[1]
        except DecodeError as error:
            self.drops.add(error.reason)
            return None

    def _reached(self, answered: bool) -> None:
        """Track since when the replay service (every shard) has stopped answering."""
        if answered:
            self.unreachable_since = None
        elif self.unreachable_since is None:
            self.unreachable_since = time.monotonic()

    def _next_sample(self) -> tuple[Sample, np.ndarray] | None:
        if self.prefetch:
            try:
                return self.prefetched.get_nowait()
            except queue.Empty:
                pass
        return self._request()

    def _prefetch_loop(self) -> None:
        while not self._stop.is_set():
            drawn = self._request()
            if drawn is None:
                self._stop.wait(self.RETRY_S)
                continue
            while not self._stop.is_set():
                try:
                    self.prefetched.put(drawn, timeout=0.1)
                    break
                except queue.Full:
                    continue
