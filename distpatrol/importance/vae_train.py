"""`distpatrol vae train`: train a VAE-UNet on a dataset folder, with checkpoints, per-epoch metrics and pictures."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from distpatrol.config.load import dump_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.errors import InputError
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.importance.files import write_atomic, write_json
from distpatrol.importance.optimizer_state import load_optimizer, save_optimizer
from distpatrol.importance.trainer import VAEHyper, VAETrainer, pick_device, validation_estimate
from distpatrol.models.vae_checkpoint import load_vae, save_vae
from distpatrol.models.vae_unet import VAEUNet
from distpatrol.viz.vae import render_vae_curves, render_vae_examples

CHECKPOINT = "vae.safetensors"
"""The best checkpoint (lowest validation MSE), for env.estimator_weights."""
LAST = "last.safetensors"
OPTIMIZER = ("optimizer.safetensors", "optimizer.json")
STATE = "state.json"
METRICS = "metrics.csv"
CURVES = "loss_curves.png"
EXAMPLES = "examples.png"
COLUMNS = ("epoch", "loss", "recon", "kl", "perceptual", "val_mse", "lr", "seconds", "samples_per_s")


class TrainingError(InputError):
    """A run folder that cannot be continued with the given settings."""


def train_vae(
    cfg: ExperimentConfig,
    data: Path,
    out: Path,
    *,
    epochs: int | None = None,
    device: str = "auto",
    init: Path | None = None,
    make_progress: Callable[[str, int], Any] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Train for `epochs` (default vae.epochs) on the dataset in `data`, writing the run folder `out`.

    `init`: a VAE-UNet file to start from instead of random weights (of vae.width, trained on maps of
    the dataset's shape; the optimizer starts afresh), as when a model learnt on one lake is taught
    another. The file's sha256 joins the run's settings, so a continued run names the same file.

    `out` receives config.yaml, vae.safetensors (best validation MSE; its info holds benchmark,
    map_shape, epoch, val_mse, perceptual, width and the hyper-parameters), last.safetensors with
    the optimizer state (optimizer.safetensors + optimizer.json) and state.json (history, best epoch),
    metrics.csv, loss_curves.png and examples.png. If `out` already holds a run of the same data and
    settings it continues after its last finished epoch (so `epochs` counts from the run's start); a
    cosine run's rates depend on its epochs, so it is continued only to the same number (a constant one to any).

    Raises:
        TrainingError: `out` holds a run of other data or settings, or `init` does not fit them.
        DatasetError: `data` is not a finished dataset folder.
    """
    out = Path(out)
    vae = cfg.vae
    epochs = epochs or vae.epochs
    train, val = DatasetSplit(data, "train"), DatasetSplit(data, "val")
    benchmark = train.manifest["benchmark"]
    hyper = VAEHyper.resolve(vae, benchmark)
    torch.set_num_threads(vae.threads)
    torch.manual_seed(vae.seed)
    estimate = validation_estimate(cfg.env, train)
    trainer = VAETrainer(model=VAEUNet(width=vae.width), hyper=hyper, perceptual=vae.perceptual, train=train, val=val,
                         batch_size=vae.batch_size, seed=vae.seed, device=pick_device(device), **estimate,
                         schedule=vae.lr_schedule, epochs=epochs)
    settings = {"dataset": _digest(train.manifest["settings"]), "width": vae.width, "hyper": dataclasses.asdict(hyper),
                "batch_size": vae.batch_size, "perceptual": vae.perceptual, "seed": vae.seed, "estimate": estimate,
                **_schedule_settings(vae.lr_schedule, epochs)}
    if init is not None:
        settings["init"] = _start_from(Path(init), trainer, train.manifest["map"]["shape"])
    state = _resume(out, settings, trainer)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(dump_config(cfg))
    first = state["epoch"] + 1
    batches = len(train) // vae.batch_size + (len(train) % vae.batch_size >= 2)
    progress = make_progress("vae train", batches * max(epochs - state["epoch"], 0)) if make_progress else None
    info = {"benchmark": benchmark, "map": train.manifest["map"]["name"], "map_shape": train.manifest["map"]["shape"],
            "perceptual": trainer.loss.perceptual_name, "width": vae.width, **dataclasses.asdict(hyper),
            "dataset": settings["dataset"], "train_samples": len(train), "mission_steps": train.manifest["mission_steps"],
            "val_estimate": estimate,
            **({"init": str(init), "init_sha256": settings["init"]} if init is not None else {})}
    for epoch in range(first, epochs + 1):
        done = (epoch - first) * batches

        def on_batch(seen: int, loss: float, epoch: int = epoch, done: int = done) -> None:
            if progress:
                progress.update(done + -(-seen // vae.batch_size), epoch=epoch, loss=loss)

        stats = trainer.train_epoch(epoch, on_batch)
        val_mse = trainer.validate()
        row = {"epoch": epoch, **{k: stats[k] for k in ("loss", "recon", "kl", "perceptual")}, "val_mse": val_mse,
               "lr": stats["lr"], "seconds": stats["seconds"], "samples_per_s": stats["samples"] / max(stats["seconds"], 1e-9)}
        state["history"].append(row)
        state["epoch"] = epoch
        if np.isfinite(val_mse) and (state["best_val_mse"] is None or val_mse < state["best_val_mse"]):
            state["best_epoch"], state["best_val_mse"] = epoch, val_mse
            save_vae(trainer.model, out / CHECKPOINT, info={**info, "epoch": epoch, "val_mse": val_mse})
        save_vae(trainer.model, out / LAST, info={**info, "epoch": epoch, "val_mse": val_mse})
        save_optimizer(trainer.optimizer, out / OPTIMIZER[0], out / OPTIMIZER[1])
        write_json(out / STATE, state)
        _write_metrics(out / METRICS, state["history"])
        if log:
            best = "none" if state["best_epoch"] is None else f"{state['best_val_mse']:.5f} at epoch {state['best_epoch']}"
            log(f"[vae train] epoch {epoch}/{epochs}  loss {row['loss']:.4g}  recon {row['recon']:.4g}  kl {row['kl']:.4g}  "
                f"perceptual {row['perceptual']:.4g}  val MSE {val_mse:.5f} (best {best})  {row['samples_per_s']:,.0f} samples/s")
    if progress:
        progress.close()
    files = _pictures(out, trainer, state, benchmark)
    new = state["history"][first - 1 :]
    return {
        "checkpoint": str(out / CHECKPOINT), "best_epoch": state["best_epoch"], "val_mse": state["best_val_mse"],
        "epochs": state["epoch"], "hyper": dataclasses.asdict(hyper), "width": vae.width,
        "samples_per_s": float(np.mean([r["samples_per_s"] for r in new])) if new else None, "files": files,
    }


def _resume(out: Path, settings: dict[str, Any], trainer: VAETrainer) -> dict[str, Any]:
    """The state to continue from: the run folder's own (its weights and optimizer restored) or a fresh one."""
    path = out / STATE
    if not path.is_file():
        if out.exists() and any(out.iterdir()):
            raise TrainingError(f"{out} is not empty and holds no {STATE}; give an empty or new run folder")
        return {"settings": settings, "epoch": 0, "best_epoch": None, "best_val_mse": None, "history": []}
    state = json.loads(path.read_text())
    if state["settings"] != settings:
        changed = sorted(k for k in settings.keys() | state["settings"].keys() if settings.get(k) != state["settings"].get(k))
        raise TrainingError(f"{out} holds a run with other {', '.join(changed)}; use another run folder or the same settings")
    model, _ = load_vae(out / LAST, trainer.device)
    trainer.model.load_state_dict(model.state_dict())
    load_optimizer(trainer.optimizer, out / OPTIMIZER[0], out / OPTIMIZER[1])
    return state


def _start_from(path: Path, trainer: VAETrainer, map_shape: list[int]) -> str:
    """Load the weights of the VAE-UNet file at `path` into the trainer's model; returns the file's sha256."""
    try:
        model, info = load_vae(path, trainer.device)
    except (FileNotFoundError, ValueError) as err:
        raise TrainingError(f"--init: {err}") from err
    if model.width != trainer.model.width:
        raise TrainingError(f"--init: {path} has width {model.width}, vae.width is {trainer.model.width}")
    if list(info.get("map_shape", map_shape)) != list(map_shape):
        raise TrainingError(f"--init: {path} was trained on {info['map_shape']} maps, the dataset's are {list(map_shape)}")
    trainer.model.load_state_dict(model.state_dict())
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _pictures(out: Path, trainer: VAETrainer, state: dict[str, Any], benchmark: str) -> dict[str, str]:
    """The loss curves and, with the best weights, a Fig. 6-style grid of validation examples at spread mission fractions."""
    files = {"checkpoint": str(out / CHECKPOINT), "last": str(out / LAST), "metrics": str(out / METRICS)}
    if not state["history"]:
        return files
    files["curves"] = str(render_vae_curves(out / CURVES, state["history"], title=f"VAE-UNet on {benchmark}"))
    if state["best_epoch"] is None:
        return files
    best, _ = load_vae(out / CHECKPOINT, trainer.device)
    trainer.model.load_state_dict(best.state_dict())
    val = trainer.val
    n, s = min(3, val.ground_truths), len(val.steps)
    snaps = np.rint(np.linspace(0, s - 1, n)).astype(np.int64)
    index = np.arange(n) * s + snaps
    obs, truth = val.batch(index)
    labels = [f"val GT {e}, step {val.steps[k]} ({val.fractions[k]:.0%})" for e, k in zip(range(n), snaps, strict=True)]
    files["examples"] = str(render_vae_examples(
        out / EXAMPLES, obs[:, 0], obs[:, 1], trainer.predict(obs), truth, val.mask, labels=labels,
        title=f"{benchmark}: epoch {state['best_epoch']}, validation MSE {state['best_val_mse']:.4f}",
    ))
    return files


def _write_metrics(path: Path, history: list[dict[str, Any]]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: row[k] for k in COLUMNS} for row in history)
    write_atomic(path, text.getvalue().encode())


def _schedule_settings(schedule: str, epochs: int) -> dict[str, Any]:
    """The schedule's part of a run's settings: a cosine run's rates depend on its epochs, so they join it;
    a constant run may be continued to any number of epochs."""
    return {} if schedule == "constant" else {"lr_schedule": schedule, "epochs": epochs}


def _digest(settings: dict[str, Any]) -> str:
    """SHA-256 of a dataset's settings, naming the data a run was trained on."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()
