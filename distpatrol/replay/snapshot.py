"""Replay snapshots: every array of a ReplayBuffer as .npy files (no pickle) and its counters as JSON, sealed."""

from __future__ import annotations

import ctypes
import ctypes.util
import json
import operator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from distpatrol.replay.buffer import NStepStreams, ReplayBuffer
from distpatrol.replay.samplers import PrioritizedSampler
from distpatrol.sealed import SealError, verify_sealed, write_sealed

FORMAT = "distpatrol-replay/1"
META_FILE = "replay.json"

#: Arrays restored in place (their shapes are fixed by the config); the two big ones only up to what was written.
_FIXED = (
    "storage.outgoing", "storage.live", "storage.state_writer.generation", "writer.generation",
)
_FILLED = {"storage.state_records": "storage.state_writer", "storage.transitions": "writer"}
_SAMPLER = {True: ("sampler.tree.grid", "sampler.tree.sums", "sampler.tree.mins"), False: ("sampler.live",)}
#: Arrays that grow with the streams seen, replaced on restore.
_GROWN = tuple(f"streams.{name}" for name in NStepStreams._GROWN)
_COUNTERS = (
    "storage.size", "storage.state_writer.cursor", "writer.cursor", "streams.count", "streams.pending",
    "limiter.inserted", "limiter.sampled", "limiter.excused", "gaps", "inserted", "sampled", "evicted",
)
_SAMPLER_COUNTERS = {True: ("sampler.max_priority",), False: ("sampler.high",)}
#: What must match between a snapshot and the buffer it is restored into.
_SHAPE = ("capacity", "n_agents", "height", "width", "trail_length", "n_step", "gamma", "prioritized", "alpha", "eps")


class SnapshotError(SealError):
    """A replay snapshot that is incomplete, altered, or made for another buffer; the message names what differs."""


@dataclass
class ReplaySnapshot:
    """A ReplayBuffer's contents, copied out of it (arrays by dotted attribute path) and its counters."""

    arrays: dict[str, np.ndarray]
    meta: dict

    @property
    def nbytes(self) -> int:
        """Bytes of the copied arrays."""
        return sum(a.nbytes for a in self.arrays.values())


def capture(rb: ReplayBuffer) -> ReplaySnapshot:
    """Copy everything `rb` holds (the caller holds the buffer's lock; writing happens later, outside it)."""
    prioritized = isinstance(rb.sampler, PrioritizedSampler)
    arrays = {path: operator.attrgetter(path)(rb).copy() for path in (*_FIXED, *_SAMPLER[prioritized], *_GROWN)}
    for path, writer in _FILLED.items():
        arrays[path] = operator.attrgetter(path)(rb)[: operator.attrgetter(writer)(rb).filled].copy()
    for worker, table in rb.streams.lake_streams.items():
        arrays[f"lake_streams.{worker}"] = table.copy()
    counters = {path: operator.attrgetter(path)(rb) for path in (*_COUNTERS, *_SAMPLER_COUNTERS[prioritized])}
    meta = {
        "format": FORMAT, "shape": _shape(rb), "counters": counters,
        "next_seq": {str(w): s for w, s in rb.next_seq.items()}, "rng": rb.rng.bit_generator.state,
    }
    return ReplaySnapshot(arrays=arrays, meta=json.loads(json.dumps(meta)))


def write_snapshot(snapshot: ReplaySnapshot, folder: Path) -> Path:
    """Write a captured snapshot as a sealed folder (replacing one there); returns it."""

    def fill(partial: Path) -> None:
        for path, array in snapshot.arrays.items():
            np.save(partial / f"{path}.npy", array, allow_pickle=False)
        (partial / META_FILE).write_text(json.dumps(snapshot.meta, indent=1))

    return write_sealed(folder, fill)


def read_snapshot(folder: Path) -> ReplaySnapshot:
    """A snapshot written by write_snapshot, after checking its seal; SnapshotError otherwise."""
    folder = Path(folder)
    try:
        verify_sealed(folder, (META_FILE,))
    except SealError as error:
        raise SnapshotError(f"{error}: the replay snapshot cannot be used") from None
    meta = json.loads((folder / META_FILE).read_text())
    if meta.get("format") != FORMAT:
        raise SnapshotError(f"{folder / META_FILE}: format {meta.get('format')!r}, expected {FORMAT!r}")
    arrays = {}
    for path in sorted(folder.glob("*.npy")):
        try:
            arrays[path.stem] = np.load(path, allow_pickle=False)
        except ValueError as error:
            raise SnapshotError(f"{path}: not a plain array ({error})") from None
    return ReplaySnapshot(arrays=arrays, meta=meta)


def restore(rb: ReplayBuffer, snapshot: ReplaySnapshot) -> None:
    """Make `rb` (freshly built from the same config) hold exactly what the snapshot holds.

    Raises:
        SnapshotError: when the snapshot was made for a buffer of another shape, or an array is
            missing or of another dtype or shape (nothing is changed then).
    """
    meta, arrays = snapshot.meta, snapshot.arrays
    shape = _shape(rb)
    for key in _SHAPE:
        if meta["shape"].get(key) != shape[key]:
            raise SnapshotError(f"replay snapshot: {key} = {meta['shape'].get(key)!r}, this buffer has {shape[key]!r}")
    prioritized = isinstance(rb.sampler, PrioritizedSampler)
    fixed = (*_FIXED, *_SAMPLER[prioritized])
    for path in (*fixed, *_FILLED):
        target, array = operator.attrgetter(path)(rb), _array(arrays, path)
        exact = path not in _FILLED
        if array.dtype != target.dtype or array.shape[1:] != target.shape[1:] or (
            array.shape[0] != target.shape[0] if exact else array.shape[0] > target.shape[0]
        ):
            raise SnapshotError(f"replay snapshot: {path} is {array.dtype}{list(array.shape)}, expected "
                                f"{target.dtype}{list(target.shape)}")
    for path in _GROWN:
        if _array(arrays, path).dtype != operator.attrgetter(path)(rb).dtype:
            raise SnapshotError(f"replay snapshot: {path} is {arrays[path].dtype}, expected {operator.attrgetter(path)(rb).dtype}")
    for path in (*fixed, *_FILLED):  # in place: the buffer and its kernels hold views of these
        target, array = operator.attrgetter(path)(rb), arrays[path]
        target[: len(array)] = array
    for path in _GROWN:
        setattr(rb.streams, path.split(".", 1)[1], arrays[path].copy())
    rb.streams.lake_streams = {
        int(name.split(".", 1)[1]): array.astype(np.int64) for name, array in arrays.items() if name.startswith("lake_streams.")
    }
    for path, value in meta["counters"].items():
        owner, _, name = path.rpartition(".")
        setattr(operator.attrgetter(owner)(rb) if owner else rb, name, value)
    rb.next_seq = {int(w): int(s) for w, s in meta["next_seq"].items()}
    rb.rng.bit_generator.state = meta["rng"]


def _shape(rb: ReplayBuffer) -> dict:
    config, storage = rb.config, rb.storage
    record = storage.state_records.dtype
    return {
        "capacity": rb.capacity, "n_agents": storage.n_agents, "height": record["idleness"].shape[0],
        "width": record["idleness"].shape[1], "trail_length": record["trail"].shape[1], "n_step": config.n_step,
        "gamma": rb.streams.gamma, "prioritized": config.prioritized, "alpha": config.alpha, "eps": config.eps,
    }


def _array(arrays: dict, path: str) -> np.ndarray:
    if path not in arrays:
        raise SnapshotError(f"replay snapshot: {path}.npy is missing")
    return arrays[path]


def release_freed_memory() -> None:
    """Hand the heap freed since (a snapshot's copies) back to the OS, where the C library can (glibc's malloc_trim).

    Copies made on another thread land in that thread's malloc arena, which keeps them after they are
    freed: measured in a 30-minute run, each replay snapshot left the replay service 6-14 MiB bigger.
    """
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


def _glibc():
    """The C library if it has malloc_trim (glibc), else None."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "malloc_trim") else None


_LIBC = _glibc()
