"""`distpatrol models compare`: the models to run, the episode batches, the progress lines and the report."""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.compare import FRACTIONS, WEIGHT_FLOOR, build_fleet, merge, record_missions, replay, table_steps
from distpatrol.importance.compare_report import write_report
from distpatrol.importance.missions import BENCHMARKS
from distpatrol.maps import load_lake
from distpatrol.models.registry import ESTIMATORS, estimator_options, make_estimator


def benchmark_config(cfg: ExperimentConfig, benchmark: str | None, map_spec: str | None) -> ExperimentConfig:
    """cfg with env.benchmark / env.dynamic set from a BENCHMARKS name and env.map from `map_spec` (None keeps them)."""
    env = cfg.env
    if benchmark is not None:
        if benchmark not in BENCHMARKS:
            raise ValueError(f"unknown benchmark {benchmark!r}; choose one of {', '.join(BENCHMARKS)}")
        name, dynamic = BENCHMARKS[benchmark]
        env = dataclasses.replace(env, benchmark=name, dynamic=dynamic)
    if map_spec is not None:
        env = dataclasses.replace(env, map=map_spec)
    return dataclasses.replace(cfg, env=env)


def benchmark_name(cfg: ExperimentConfig) -> str:
    """The BENCHMARKS name of cfg.env."""
    return f"{cfg.env.benchmark}_dynamic" if cfg.env.dynamic else cfg.env.benchmark


def compare_models(
    cfg: ExperimentConfig,
    out: Path,
    *,
    models: Sequence[str] = ESTIMATORS,
    episodes: int = 100,
    seed: int | None = None,
    batch: int | None = None,
    steps: int | None = None,
    gp_every: int = 1,
    vae: Path | None = None,
    floor: float = WEIGHT_FLOOR,
    log: TextIO = sys.stderr,
) -> dict:
    """Paired comparison of `models` over `episodes` NRPP missions of cfg.env, written to `out`; returns summary.json.

    Episode i uses seed + i (default evaluate.seed). Each batch of missions is flown once; the
    recorded samples and ground truths are replayed into every model. vae_unet runs only with `vae`
    (a file of `save_vae`); otherwise it is skipped and the summary says why.
    """
    unknown = [m for m in models if m not in ESTIMATORS]
    if unknown or not models or len(set(models)) != len(models):
        raise ValueError(f"models must be distinct names of {', '.join(ESTIMATORS)}, got {list(models)}")
    if episodes < 1 or gp_every < 1 or (steps is not None and steps < 1) or (batch is not None and batch < 1):
        raise ValueError("episodes, gp_every, steps and batch must be >= 1")
    seed = cfg.evaluate.seed if seed is None else seed
    batch = min(batch or cfg.env.batch, episodes)
    env_cfg = cfg.env
    mask = load_lake(env_cfg.map, cell_size_m=env_cfg.cell_size_m).mask
    skipped, vae_model, vae_info = {}, None, None
    if "vae_unet" in models:
        if vae is None:
            skipped["vae_unet"] = "no --vae PATH given (a file written by `distpatrol vae train`)"
        else:
            vae_model, vae_info = _load_vae(Path(vae), env_cfg.map, mask.shape)
    run = [m for m in models if m not in skipped]
    if not run:
        raise ValueError(f"no model left to compare: {skipped}")
    for m, why in skipped.items():
        print(f"[models] skipping {m}: {why}", file=log, flush=True)

    def make(name: str):
        def build(b: int):
            return make_estimator(name, mask, b, model=vae_model, seed=seed, **estimator_options(env_cfg))
        return build

    every = {m: gp_every if m == "gp" else 1 for m in run}
    seeds = np.uint64(seed) + np.arange(episodes, dtype=np.uint64)
    chunks = [seeds[i : i + batch] for i in range(0, episodes, batch)]
    fleets = {}
    recordings, traces = [], {m: [] for m in run}
    fleet_s = 0.0
    warnings: list[str] = []
    print(
        f"[models] {benchmark_name(cfg)} on {env_cfg.map}: {episodes} episodes of {env_cfg.n_agents} NRPP agents "
        f"in {len(chunks)} batches; models {', '.join(run)}; gp refit every {gp_every} step(s)",
        file=log, flush=True,
    )
    for i, chunk in enumerate(chunks):
        b = len(chunk)
        if b not in fleets:
            fleets[b] = build_fleet(cfg, b, seed=seed)
        env, planner = fleets[b]
        t0 = time.perf_counter()
        rec = record_missions(env, planner, chunk, max_steps=steps)
        fleet_s += time.perf_counter() - t0
        recordings.append(rec)
        done = sum(len(c) for c in chunks[: i + 1])
        print(
            f"[models] fleet batch {i + 1}/{len(chunks)}: {b} missions of {rec.lengths.min()}-{rec.lengths.max()} steps "
            f"({time.perf_counter() - t0:.1f} s)", file=log, flush=True,
        )
        trained = (vae_info or {}).get("mission_steps")
        if not warnings and trained is not None and rec.lengths.max() > trained:
            warnings.append(f"vae_unet was trained on missions of {trained} steps, these run to {rec.lengths.max()}: "
                            f"past step {trained} it meets inputs it never saw (--steps {trained} keeps to its range)")
            print(f"[models] warning: {warnings[-1]}", file=log, flush=True)
        for m in run:
            t0 = time.perf_counter()
            trace = replay(make(m), rec, every=every[m], floor=floor)
            traces[m].append(trace)
            final = np.take_along_axis(trace.errors["rmse"], rec.lengths[:, None], axis=1)[:, 0]
            ms = np.median([row[3] for row in trace.timings])
            print(
                f"[models] {m:8s} batch {i + 1}/{len(chunks)} ({done}/{episodes} episodes): RMSE at 100 % {final.mean():.4f}, "
                f"{ms:.2f} ms/update (median), {time.perf_counter() - t0:.1f} s", file=log, flush=True,
            )
    lengths = np.concatenate([r.lengths for r in recordings])
    settings = {
        "benchmark": benchmark_name(cfg),
        "map": env_cfg.map,
        "map_shape": list(mask.shape),
        "water_cells": int(mask.sum()),
        "n_agents": env_cfg.n_agents,
        "planner": "nrpp",
        "episodes": episodes,
        "seeds": [int(seeds[0]), int(seeds[-1])],
        "batch": batch,
        "max_distance": env_cfg.max_distance,
        "step_cap": steps,
        "mission_steps": [int(lengths.min()), int(lengths.max())],
        "table_steps": "round-half-up of 0.33 / 0.66 / 1.0 x each mission's own length (at least step 1)",
        "table_step_range": {
            f"{round(100 * f)}%": [int(s.min()), int(s.max())] for f, s in zip(FRACTIONS, table_steps(lengths).T, strict=True)
        },
        "myopic_radius": env_cfg.estimator_radius,
        "knn_radius": env_cfg.knn_radius,
        "gp_every": gp_every,
        "gp_cadence": (
            "refit every step (the paper)" if gp_every == 1 else
            f"refit every {gp_every} steps and at each mission's 33/66/100 % steps, estimate held in between"
        ),
        "weighted_rmse": f"sqrt(sum c e^2 / sum c) over water, c = clip(omega1, {floor}, 1) (authors' code, spec §7.1)",
        "r2": "1 - SSE/SST over water with the ground truth as reference (the authors' swapped arguments are not reproduced)",
        "ci": "95 % Student t interval over episodes",
        "update_time": "update + predict of one step, per lake: a batched call's time / lakes still running; "
                       "held models (every > 1): each fresh prediction of one lake",
        "vae": str(vae) if vae_model is not None else None,
        "vae_info": vae_info,
        "vae_samples": env_cfg.vae_samples,
        "vae_keep_measured": estimator_options(env_cfg)["vae_keep_measured"],
        "skipped": skipped,
        "warnings": warnings,
    }
    comparison = merge(run, recordings, traces, fleet_s=fleet_s, settings=settings)
    return write_report(comparison, Path(out), cfg)


def _load_vae(path: Path, map_spec: str, shape: tuple[int, int]):
    """The VAE-UNet in `path` (torch, imported only here) and its info; ValueError when trained on another map shape."""
    from distpatrol.models.vae_checkpoint import load_vae

    model, info = load_vae(path)
    if "map_shape" in info and list(info["map_shape"]) != list(shape):
        raise ValueError(f"--vae: {path} was trained on {info['map_shape']} maps, the lake {map_spec!r} is {list(shape)}")
    return model, info
