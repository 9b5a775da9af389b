"""One split of a VAE dataset folder in memory (uint8), served as float batches of (observation, ground truth)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from distpatrol.importance.dataset import SPLITS, load_mask, read_manifest
from distpatrol.importance.files import load_array


class DatasetSplit:
    """Ground truths x snapshots of one split; sample i is snapshot i % S of ground truth i // S.

    Every chunk is checked against the SHA-256 in the manifest as it is read.
    ``split.batch(np.arange(4))`` gives 4 observations (4, 2, H, W) and their ground truths (4, H, W),
    float32 in [0, 1], as `SampleMap.observation` and the ground truth's field hold them (to 1/255).
    """

    def __init__(self, root: Path, split: str):
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
        root = Path(root)
        self.manifest = read_manifest(root)
        self.split = split
        self.mask = load_mask(root, self.manifest)
        """(H, W) bool water."""
        chunks = self.manifest["splits"][split]["chunks"]
        h, w = self.mask.shape
        s = len(self.manifest["snapshot_steps"])

        def stack(name: str, depth: int) -> np.ndarray:
            parts = [load_array(root / c["files"][name]["path"], c["files"][name]["sha256"]) for c in chunks]
            return np.concatenate(parts) if parts else np.zeros((0, depth, h, w), np.uint8)

        self.visited = stack("visited", s)
        """(E, S, H, W) uint8 0/1 visit masks."""
        self.samples = stack("samples", s)
        """(E, S, H, W) uint8 sample maps x 255."""
        self.truth = stack("truth", s if self.manifest["dynamic"] else 1)
        """(E, T, H, W) uint8 ground truths x 255 (T = 1 static, S dynamic)."""
        self.steps = np.asarray(self.manifest["snapshot_steps"], dtype=np.int64)
        """(S,) fleet step of each snapshot."""
        self.fractions = self.steps / self.manifest["mission_steps"]
        """(S,) the mission fraction of each snapshot."""

    @property
    def ground_truths(self) -> int:
        """Number of ground truths E."""
        return len(self.visited)

    def __len__(self) -> int:
        return self.visited.shape[0] * self.visited.shape[1]

    def batch(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observations (n, 2, H, W) float32 (visit mask, sample map) and ground truths (n, H, W) float32 of samples `index`."""
        e, s = np.divmod(np.asarray(index, dtype=np.int64), self.visited.shape[1])
        obs = np.stack([self.visited[e, s], self.samples[e, s]], axis=1).astype(np.float32)
        obs[:, 1] /= 255.0
        truth = self.truth[e, s if self.truth.shape[1] > 1 else 0].astype(np.float32) / 255.0
        return obs, truth
