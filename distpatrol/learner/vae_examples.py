"""ExampleBuffer: the learner's bounded ring of recent (observation, ground truth) pairs for online VAE training."""

from __future__ import annotations

import threading

import numpy as np


class ExampleBuffer:
    """The latest `capacity` examples of (H, W) maps; each one past it replaces the oldest (counted in `dropped`).

    Thread-safe: the transport's thread adds while the learner's samples.

    Examples:
        >>> buffer = ExampleBuffer(2, 3, 4)
        >>> buffer.add(np.ones((3, 3, 4), bool), np.zeros((3, 3, 4), np.float32), np.zeros((3, 3, 4), np.float32))
        >>> len(buffer), buffer.received, buffer.dropped
        (2, 3, 1)
    """

    def __init__(self, capacity: int, height: int, width: int):
        self.capacity = capacity
        self.obs = np.zeros((capacity, 2, height, width), dtype=np.float32)
        """(capacity, 2, H, W): visit mask and sample map, the estimator's input (`SampleMap.observation`)."""
        self.truth = np.zeros((capacity, height, width), dtype=np.float32)
        self.received = 0
        """Examples added, all time."""
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return min(self.received, self.capacity)

    @property
    def dropped(self) -> int:
        """Examples pushed out by newer ones."""
        return max(self.received - self.capacity, 0)

    def add(self, visited: np.ndarray, samples: np.ndarray, truth: np.ndarray) -> None:
        """Append R examples, (R, H, W) each."""
        with self._lock:
            slots = (self.received + np.arange(len(visited))) % self.capacity
            self.obs[slots, 0] = visited
            self.obs[slots, 1] = samples
            self.truth[slots] = truth
            self.received += len(visited)

    def snapshot(self) -> tuple[dict[str, np.ndarray], int]:
        """The filled slots ("obs", "truth": copies, in slot order) and `received`: what `restore` takes back."""
        with self._lock:
            n = len(self)
            return {"obs": self.obs[:n].copy(), "truth": self.truth[:n].copy()}, self.received

    def restore(self, arrays: dict[str, np.ndarray], received: int) -> None:
        """Put back the ring of a `snapshot` (slots, and `received`, which places the next example).

        Raises:
            ValueError: naming the array missing or not of this ring's shape and dtype (a ring of another size or map).
        """
        n = min(received, self.capacity)
        for name, into in (("obs", self.obs), ("truth", self.truth)):
            saved = arrays.get(name)
            expected = ((n, *into.shape[1:]), into.dtype)
            if saved is None or (saved.shape, saved.dtype) != expected:
                found = "missing" if saved is None else f"{saved.shape} {saved.dtype}"
                raise ValueError(f"{name}: {found}, this ring of {self.capacity} takes {expected[0]} {expected[1]} after {received}")
        with self._lock:
            self.obs[:n], self.truth[:n] = arrays["obs"], arrays["truth"]
            self.received = received

    def sample(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """`n` distinct examples drawn uniformly (n <= len): observations (n, 2, H, W) and ground truths (n, H, W), copies."""
        with self._lock:
            index = rng.choice(len(self), size=n, replace=False)
            return self.obs[index], self.truth[index]
