"""Importance-model speed: ms per update + predict at M samples along NRPP paths, and VAE-UNet inference maps/s."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.compare import Recording, build_fleet, record_missions
from distpatrol.models.registry import ESTIMATORS, estimator_options, make_estimator
from distpatrol.models.vae_checkpoint import load_vae
from distpatrol.models.vae_unet import VAEUNet

#: Sample counts M at which each model's update is timed.
SAMPLES = (100, 400, 800)
#: Lakes per VAE inference call, and torch threads, of the maps/s figures.
VAE_BATCHES = (1, 16)
VAE_THREADS = (1, 2)


def bench_models(
    cfg: ExperimentConfig,
    *,
    samples: Sequence[int] = SAMPLES,
    missions: int = 3,
    vae: Path | None = None,
    threads: int = 1,
    seconds: float = 1.0,
) -> dict:
    """Time every model on `missions` NRPP missions of cfg.env (one lake per model, median over missions).

    The per-model timings run with `threads` torch and BLAS threads (a 2-core machine shared with
    other jobs gives erratic GP times with unlimited BLAS pools).

    At each M the model gets, untimed, a mission's samples up to the step before M is reached,
    then one timed update (that step's samples) + predict; one untimed run warms each model up.
    The VAE is the file `vae`, or an untrained VAEUNet of width cfg.vae.width (speed does not
    depend on the weights); its maps/s are `VAEUNetEstimator.predict` calls (input maps + one
    prior pass) over B lakes, for `seconds` each.
    """
    if missions < 1 or not samples or min(samples) < 1:
        raise ValueError("missions and samples must be >= 1")
    env, planner = build_fleet(cfg, missions, seed=cfg.run.seed)
    rec = record_missions(env, planner, cfg.evaluate.seed + np.arange(missions, dtype=np.uint64))
    counts = np.cumsum([valid.sum(axis=1) for *_, valid in rec.updates], axis=0)  # (T + 1, missions)
    if counts[-1].min() < max(samples):
        raise ValueError(
            f"the shortest mission took {counts[-1].min()} samples, fewer than M = {max(samples)}: "
            "lower --samples or raise env.max_distance"
        )
    at = {m: np.argmax(counts >= m, axis=0) for m in samples}  # first step reaching M, per mission
    model, weights = _vae_model(cfg, vae, env.mask.shape)
    previous = torch.get_num_threads()
    try:
        torch.set_num_threads(threads)
        with _blas_threads(threads) as blas:
            ms = {}
            for name in ESTIMATORS:
                def make(b: int, name=name):
                    return make_estimator(name, env.mask, b, model=model, **estimator_options(cfg.env))
                _timed_update(make, rec, 0, int(at[min(samples)][0]))  # warm-up (first torch pass, imports)
                times = {m: [_timed_update(make, rec, i, int(s)) for i, s in enumerate(at[m])] for m in samples}
                ms[name] = {str(m): round(float(np.median(t)), 4) for m, t in times.items()}
        options = estimator_options(cfg.env)
        rates = {f"threads_{n}": {f"batch_{b}": round(_vae_rate(model, rec, b, n, seconds, options), 1) for b in VAE_BATCHES}
                 for n in VAE_THREADS}
    finally:
        torch.set_num_threads(previous)
    top = str(max(samples))
    return {
        "bench": "models",
        "map": cfg.env.map,
        "map_shape": list(env.mask.shape),
        "water_cells": int(env.mask.sum()),
        "benchmark": cfg.env.benchmark,
        "n_agents": cfg.env.n_agents,
        "missions": missions,
        "samples": list(samples),
        "samples_reached": {str(m): float(np.mean([counts[s, i] for i, s in enumerate(at[m])])) for m in samples},
        "torch_threads": threads,
        "blas_threads": blas,
        "ms_per_update": ms,
        "vae_weights": weights,
        "vae_width": model.width,
        "vae_maps_per_s": rates,
        "vae_samples": cfg.env.vae_samples,
        "vae_vs_gp_speedup": round(ms["gp"][top] / ms["vae_unet"][top], 2),
        "speedup_samples": int(top),
    }


@contextlib.contextmanager
def _blas_threads(threads: int):
    """Limit the BLAS pools (the GP's linear algebra) to `threads` where threadpoolctl exists; yields the limit or None."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield None
        return
    with threadpool_limits(threads):
        yield threads


def _vae_model(cfg: ExperimentConfig, vae: Path | None, shape: tuple[int, int]) -> tuple[VAEUNet, str]:
    """The VAE in `vae` with its path, or an untrained one of the config width with "untrained"."""
    if vae is None:
        return VAEUNet(width=cfg.vae.width).eval(), "untrained"
    model, info = load_vae(Path(vae))
    if "map_shape" in info and list(info["map_shape"]) != list(shape):
        raise ValueError(f"--vae: {vae} was trained on {info['map_shape']} maps, the lake {cfg.env.map!r} is {list(shape)}")
    return model, str(vae)


def _lake(rec: Recording, t: int, i: int) -> tuple[np.ndarray, ...]:
    """Step t's samples of lake i as (1, K) arrays."""
    return tuple(a[i : i + 1] for a in rec.updates[t])


def _timed_update(make, rec: Recording, i: int, step: int) -> float:
    """ms of one update (step `step` of mission i) + predict, after the earlier steps were fed untimed."""
    est = make(1)
    est.reset(np.arange(1))
    for t in range(step):
        est.update(*_lake(rec, t, i))
    t0 = time.perf_counter()
    est.update(*_lake(rec, step, i))
    est.predict()
    return 1000 * (time.perf_counter() - t0)


def _vae_rate(model: VAEUNet, rec: Recording, batch: int, threads: int, seconds: float, options: dict) -> float:
    """Maps/s of VAEUNetEstimator.predict (made with the env's `estimator_options`) over `batch` lakes holding the
    first half of mission 0, with `threads` threads."""
    torch.set_num_threads(threads)
    est = make_estimator("vae_unet", rec.mask, batch, model=model, **options)
    for t in range(len(rec.updates) // 2):
        est.update(*(np.repeat(a, batch, axis=0) for a in _lake(rec, t, 0)))
    est.predict()
    nothing = (np.zeros((batch, 1), np.int64), np.zeros((batch, 1), np.int64), np.zeros((batch, 1), np.float32),
               np.zeros((batch, 1), bool))
    calls, t0 = 0, time.perf_counter()
    while calls < 2 or time.perf_counter() - t0 < seconds:
        est.update(*nothing)  # no sample: only invalidates the cached estimate
        est.predict()
        calls += 1
    return calls * batch / (time.perf_counter() - t0)
