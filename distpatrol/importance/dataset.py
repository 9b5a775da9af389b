"""`distpatrol vae dataset`: ground truths paired with NRPP missions, written as uint8 .npy chunks and a manifest."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from distpatrol.config.schema import BenchmarkConfig, EnvConfig, ExperimentConfig
from distpatrol.errors import InputError
from distpatrol.importance.files import load_array, save_array, sha256, write_json
from distpatrol.importance.missions import BENCHMARKS, dataset_env_config, mission_env, record_missions, snapshot_steps
from distpatrol.maps import Lake, load_lake

#: Marks a distpatrol VAE dataset folder (and its layout version) in manifest.json.
FORMAT = "distpatrol-vae-dataset/1"
SPLITS = ("train", "val", "test")
#: Ground truth i of a split uses the episode seed SPLIT_SEEDS[split] + i: the splits never share a
#: seed while each holds fewer than SPLIT_SPAN ground truths, and none meets `distpatrol evaluate`'s
#: default seeds (evaluate.seed = 1,000,000 + i) or the authors' (train 0.., test 10,000..).
SPLIT_SEEDS = {"train": 10_000_000, "val": 20_000_000, "test": 30_000_000}
SPLIT_SPAN = 10_000_000
#: Ground truths per chunk file and per VecPatrolEnv batch.
CHUNK = 50
#: Seed of the NRPP planner (each lake's generator also mixes in its episode seed).
PLANNER_SEED = 0
MANIFEST = "manifest.json"
ARRAYS = ("visited", "samples", "truth")


class DatasetError(InputError):
    """A dataset folder that cannot be written or read as asked (other settings, a damaged or unfinished folder)."""


@dataclass(frozen=True)
class DatasetSpec:
    """Everything that decides a dataset's content; two runs with equal specs write identical chunks."""

    benchmark: str
    """A key of `missions.BENCHMARKS`: algae_bloom, algae_bloom_dynamic or shekel."""
    counts: dict[str, int]
    """Ground truths per split (train, val, test)."""
    snapshots: int
    """Snapshots per ground truth."""
    mission_steps: int
    """Fleet steps of each mission."""
    agents: int
    """NRPP vehicles per mission."""
    chunk: int
    """Ground truths per chunk."""
    env: EnvConfig
    """The missions' environment (`missions.dataset_env_config`, batch = chunk)."""
    bench: BenchmarkConfig
    """Ground-truth generator parameters."""

    @classmethod
    def from_config(cls, cfg: ExperimentConfig, benchmark: str, counts: dict[str, int], *, chunk: int = CHUNK) -> DatasetSpec:
        """The spec of a config's `vae` and `env` sections for `benchmark` and the split sizes `counts`."""
        if benchmark not in BENCHMARKS:
            raise DatasetError(f"unknown benchmark {benchmark!r}; choose one of {', '.join(BENCHMARKS)}")
        if set(counts) != set(SPLITS) or any(not 0 <= n < SPLIT_SPAN for n in counts.values()) or counts["train"] < 1:
            raise DatasetError(f"split sizes must be train >= 1 and val, test >= 0, each below {SPLIT_SPAN:,}; got {counts}")
        if not 1 <= chunk <= 4096:
            raise DatasetError(f"chunk must lie in 1..4096, got {chunk}")
        vae = cfg.vae
        try:
            snapshot_steps(vae.mission_steps, vae.snapshots)
        except ValueError as error:
            raise DatasetError(f"vae.snapshots, vae.mission_steps: {error}") from error
        env = dataset_env_config(cfg.env, benchmark, agents=vae.dataset_agents, mission_steps=vae.mission_steps, batch=chunk)
        if env.dynamic and cfg.benchmark.algae_model == "reference":
            raise DatasetError("benchmark.algae_model: reference is the authors' static algae bloom; algae_bloom_dynamic needs paper")
        return cls(benchmark, dict(counts), vae.snapshots, vae.mission_steps, vae.dataset_agents, chunk, env, cfg.benchmark)

    @property
    def steps(self) -> np.ndarray:
        """The fleet step of each snapshot."""
        return snapshot_steps(self.mission_steps, self.snapshots)

    def settings(self) -> dict[str, Any]:
        """The spec as plain JSON data, as stored in the manifest and compared on resume."""
        return {
            "format": FORMAT, "benchmark": self.benchmark, "counts": self.counts, "snapshots": self.snapshots,
            "mission_steps": self.mission_steps, "agents": self.agents, "chunk": self.chunk,
            "planner_seed": PLANNER_SEED, "split_seeds": SPLIT_SEEDS,
            "env": _plain(dataclasses.asdict(self.env)), "benchmark_config": dataclasses.asdict(self.bench),
        }

    @classmethod
    def from_settings(cls, settings: dict[str, Any]) -> DatasetSpec:
        """The inverse of `settings`."""
        env = dict(settings["env"], start_positions=tuple(tuple(p) for p in settings["env"]["start_positions"]))
        return cls(settings["benchmark"], dict(settings["counts"]), settings["snapshots"], settings["mission_steps"],
                   settings["agents"], settings["chunk"], EnvConfig(**env), BenchmarkConfig(**settings["benchmark_config"]))


def build_dataset(
    spec: DatasetSpec,
    out: Path,
    *,
    workers: int | None = None,
    make_progress: Callable[[str, int], Any] | None = None,
) -> dict[str, Any]:
    """Write (or finish) the dataset of `spec` in `out`; returns the final manifest.

    Each chunk of `spec.chunk` ground truths is one vectorized VecPatrolEnv batch of NRPP missions,
    generated by one of `workers` spawned processes (default min(2, CPUs); 1 runs in this process).
    Chunks are written atomically and recorded in the manifest as they finish, so running the same
    command again only makes the missing ones (after checking the SHA-256 of those on disk).

    Layout of `out`: manifest.json; mask.npy (H, W) uint8 0/1 water; <split>/<k>_visited.npy and
    <k>_samples.npy (E, S, H, W) uint8 (masks 0/1, sample maps round(255 x value)) and <k>_truth.npy
    (E, T, H, W) uint8 round(255 x value), T = 1 for a static benchmark and S for a dynamic one.

    `make_progress(label, total)` gives an object with ``update(done, force=False, **fields)`` and
    ``close()`` (`launch.progress.Progress`).

    Raises:
        DatasetError: `out` holds a dataset of other settings, or something that is not a dataset.
    """
    out = Path(out)
    lake = load_lake(spec.env.map, cell_size_m=spec.env.cell_size_m)
    manifest = _open_folder(out, spec, lake)
    done = {(split, entry["index"]) for split in SPLITS for entry in manifest["splits"][split]["chunks"]}
    tasks = []
    for split in SPLITS:
        n = spec.counts[split]
        for k, start in enumerate(range(0, n, spec.chunk)):
            if (split, k) not in done:
                tasks.append((json.dumps(spec.settings()), str(out), split, k, SPLIT_SEEDS[split] + start, min(spec.chunk, n - start)))
    total = sum(spec.counts.values())
    made = total - sum(t[-1] for t in tasks)
    progress = make_progress("vae dataset", total) if make_progress else None
    workers = workers or min(2, os.cpu_count() or 1)
    t0, fresh = time.perf_counter(), 0
    for split, entry in _run(tasks, workers):
        chunks = manifest["splits"][split]["chunks"]
        chunks.append(entry)
        chunks.sort(key=lambda e: e["index"])
        write_json(out / MANIFEST, manifest)
        made += entry["count"]
        fresh += entry["count"]
        if progress:
            progress.update(made, gts_per_s=fresh / max(time.perf_counter() - t0, 1e-9))
    manifest["complete"] = True
    write_json(out / MANIFEST, manifest)
    if progress:
        progress.update(made, force=True, gts_per_s=fresh / max(time.perf_counter() - t0, 1e-9))
        progress.close()
    return manifest


def read_manifest(root: Path) -> dict[str, Any]:
    """The manifest of a dataset folder.

    Raises:
        DatasetError: no manifest, not a distpatrol VAE dataset, or one that is not finished.
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{root}: no {MANIFEST}; make the dataset with `distpatrol vae dataset`")
    manifest = json.loads(path.read_text())
    if manifest.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a distpatrol VAE dataset (format {manifest.get('format')!r}, expected {FORMAT!r})")
    if not manifest.get("complete"):
        raise DatasetError(f"{root}: the dataset is unfinished; run the same `distpatrol vae dataset` command again to finish it")
    return manifest


def load_mask(root: Path, manifest: dict[str, Any]) -> np.ndarray:
    """The (H, W) bool water mask of a dataset, checked against its SHA-256."""
    return load_array(Path(root) / manifest["map"]["mask"], manifest["map"]["sha256"]).astype(bool)


def make_chunk(task: tuple[str, str, str, int, int, int]) -> tuple[str, dict[str, Any]]:
    """Generate and write one chunk: (settings JSON, folder, split, chunk index, first seed, count) -> its manifest entry."""
    settings, out, split, index, first_seed, count = task
    spec = DatasetSpec.from_settings(json.loads(settings))
    t0 = time.perf_counter()
    lake = load_lake(spec.env.map, cell_size_m=spec.env.cell_size_m)
    env = mission_env(dataclasses.replace(spec.env, batch=count), spec.bench, lake)
    seeds = np.arange(first_seed, first_seed + count, dtype=np.uint64)
    snaps = record_missions(env, seeds, spec.steps, planner_seed=PLANNER_SEED)
    files = {}
    for name in ARRAYS:
        rel = f"{split}/{index:04d}_{name}.npy"
        files[name] = {"path": rel, "sha256": save_array(Path(out) / rel, getattr(snaps, name))}
    entry = {"index": index, "count": count, "first_seed": first_seed, "files": files,
             "seconds": round(time.perf_counter() - t0, 3)}
    return split, entry


def _run(tasks: list, workers: int):
    """Yield make_chunk's results, in this process or over `workers` spawned ones, in completion order."""
    if workers <= 1 or len(tasks) <= 1:
        yield from map(make_chunk, tasks)
        return
    with multiprocessing.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
        yield from pool.imap_unordered(make_chunk, tasks)


def _open_folder(out: Path, spec: DatasetSpec, lake: Lake) -> dict[str, Any]:
    """The manifest to continue: a new one, or the folder's own with its damaged or missing chunks dropped."""
    settings = spec.settings()
    path = out / MANIFEST
    if path.is_file():
        manifest = json.loads(path.read_text())
        if manifest.get("format") != FORMAT:
            raise DatasetError(f"{path}: not a distpatrol VAE dataset (format {manifest.get('format')!r})")
        if manifest["settings"] != settings:
            changed = ", ".join(_differences(manifest["settings"], settings))
            raise DatasetError(f"{out} holds a dataset made with other settings ({changed}); use another folder or the same settings")
        for split in SPLITS:
            manifest["splits"][split]["chunks"] = [e for e in manifest["splits"][split]["chunks"] if _intact(out, e)]
        return manifest
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"{out} is not empty and has no {MANIFEST}; give an empty or new folder")
    h, w = lake.mask.shape
    manifest = {
        "format": FORMAT,
        "benchmark": spec.benchmark,
        "map": {"name": lake.name, "shape": [h, w], "water_cells": lake.n_water, "mask": "mask.npy",
                "sha256": save_array(out / "mask.npy", lake.mask.astype(np.uint8))},
        "snapshot_steps": spec.steps.tolist(),
        "mission_steps": spec.mission_steps,
        "dynamic": spec.env.dynamic,
        "splits": {s: {"count": spec.counts[s], "seeds": [SPLIT_SEEDS[s], SPLIT_SEEDS[s] + spec.counts[s]], "chunks": []}
                   for s in SPLITS},
        "settings": settings,
        "complete": False,
    }
    write_json(path, manifest)
    return manifest


def _intact(out: Path, entry: dict[str, Any]) -> bool:
    """Whether every file of a chunk entry is on disk with its recorded SHA-256."""
    return all((out / f["path"]).is_file() and sha256(out / f["path"]) == f["sha256"] for f in entry["files"].values())


def _differences(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two JSON trees, as 'key: old -> new'."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [d for k in sorted(old.keys() | new.keys()) for d in _differences(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [f"{prefix.rstrip('.')}: {old!r} -> {new!r}"]


def _plain(obj: Any) -> Any:
    """Tuples as lists, so the value equals its JSON round trip."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj
