"""How far the VAE-UNet is from the noise floor of a static algae dataset: its error against E[field | the lake's parameters]."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt

from distpatrol.benchmarks import configured_ground_truth
from distpatrol.importance.dataset import DatasetError, DatasetSpec, read_manifest
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.models.vae_checkpoint import load_vae

#: Edges, in cells, of the bands of distance to the nearest measured cell that the errors are split into.
BANDS = (0, 1, 3, 6, 10, 15)


def bench_floor(data: Path, vae: Path, *, step: int = 30, draws: int = 32, seed: int = 0, progress: bool = True) -> dict:
    """RMSE and per-band MSE of the VAE-UNet `vae` and of the parameter oracle on the test split of `data` at fleet step `step`.

    The test ground truths are re-drawn from their seeds and checked against the stored ones. Both
    estimates keep each measured cell's value (the truth, unquantised, as in a live mission); the
    VAE-UNet's is the mean of the dataset env's ``vae_samples`` prior draws, and the oracle's is
    `AlgaeBloomGroundTruth.expected_field` over `draws` re-runs of each lake. RMSE is over water,
    per lake, then averaged over lakes, as `distpatrol models compare` reports it.
    """
    manifest = read_manifest(Path(data))
    if manifest["benchmark"] != "algae_bloom" or manifest["dynamic"]:
        kind = "algae_bloom_dynamic" if manifest["dynamic"] else manifest["benchmark"]
        raise DatasetError(f"{data}: a {kind} dataset; the floor is defined for static algae_bloom datasets only")
    spec = DatasetSpec.from_settings(manifest["settings"])
    if spec.bench.algae_model != "paper":
        raise DatasetError(f"{data}: made with benchmark.algae_model={spec.bench.algae_model}; the floor needs the paper's generator")
    split = DatasetSplit(Path(data), "test")
    if step not in split.steps:
        raise DatasetError(f"{data}: no snapshot at step {step}; its snapshots are at steps {split.steps.tolist()}")
    lakes = split.ground_truths
    truth = configured_ground_truth(dataclasses.replace(spec.env, batch=lakes), spec.bench, split.mask)
    truth.reset(np.arange(lakes), manifest["splits"]["test"]["seeds"][0] + np.arange(lakes))
    fields = truth.field.copy()
    stored = split.truth[:, 0].astype(np.float32)
    if np.abs(np.rint(fields * 255) - stored).max() > 1:
        raise DatasetError(f"{data}: its test ground truths differ from those its seeds give with this version's generator")
    obs, _ = split.batch(np.arange(lakes) * split.visited.shape[1] + int(np.flatnonzero(split.steps == step)[0]))
    measured = obs[:, 0] > 0
    obs[:, 1] = np.where(measured, fields, 0.0)
    rng = np.random.default_rng(seed)
    oracle = np.empty_like(fields)
    for b in range(lakes):
        oracle[b] = truth.expected_field(b, draws, rng)
        if progress and ((b + 1) % 10 == 0 or b + 1 == lakes):
            print(f"[bench floor] oracle {b + 1}/{lakes} lakes", file=sys.stderr)
    oracle = np.where(measured, fields, oracle)
    model, _ = load_vae(Path(vae))
    water = torch.from_numpy(split.mask).float()
    with torch.inference_mode():
        est = model.estimate(torch.from_numpy(obs), spec.env.vae_samples, water, torch.Generator().manual_seed(seed),
                                spec.env.vae_keep_measured)
    estimates = {"vae_unet": est.numpy(), "oracle": oracle}
    errors = {name: (e - fields) ** 2 for name, e in estimates.items()}
    distance = np.stack([distance_transform_edt(~m) for m in measured])
    bands = []
    for low, high in zip(BANDS, (*BANDS[1:], np.inf)):
        cells = split.mask[None] & (distance >= low) & (distance < high)
        bands.append({"from": low, "to": None if np.isinf(high) else high, "cells_per_lake": round(float(cells.sum()) / lakes, 1),
                      "mse": {name: float(err[cells].mean()) if cells.any() else None for name, err in errors.items()},
                      "share": {name: float(err[cells].sum() / err[:, split.mask].sum()) for name, err in errors.items()}})
    rmse = {name: float(np.sqrt(err[:, split.mask].mean(axis=1)).mean()) for name, err in errors.items()}
    return {"bench": "floor", "data": str(data), "vae": str(vae), "step": step, "fraction": step / manifest["mission_steps"],
            "ground_truths": lakes, "draws": draws, "rmse": rmse, "vae_over_oracle": rmse["vae_unet"] / rmse["oracle"], "bands": bands}
