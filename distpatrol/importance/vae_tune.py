"""`distpatrol vae tune`: TPE search of the learning rate and the loss weights (paper §5.2, Table 3) on validation MSE."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import yaml

from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.importance.files import write_atomic, write_json
from distpatrol.importance.trainer import VAEHyper, VAETrainer, pick_device, validation_estimate
from distpatrol.models.vae_unet import VAEUNet

#: The authors' search space (spec §4.8): name -> (low, high, log scale). The names are the `vae` config keys.
SPACE = {
    "lr": (1e-5, 1e-2, True),
    "recon_weight": (0.1, 10.0, False),
    "kl_weight": (0.1, 10.0, False),
    "perceptual_weight": (0.1, 10.0, False),
}


def tune_vae(
    cfg: ExperimentConfig,
    data: Path,
    out: Path,
    *,
    trials: int,
    epochs: int = 3,
    device: str = "auto",
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run `trials` TPE trials (seed vae.seed), each a fresh VAE-UNet trained `epochs` epochs; minimise its best validation MSE.

    A trial's value is its best epoch's validation MSE (the authors' took the last one, spec §9.11);
    the median pruner stops trials worse than the median of earlier ones at the same epoch. `out`
    receives best_params.json, best_params.yaml (a `vae:` section to paste into a config),
    importances.json and importances.md (optuna's parameter importances, the paper's "ANOVA
    significance") and trials.csv.

    Raises:
        ImportError: optuna is missing (the `tune` extra).
    """
    try:
        import optuna
    except ImportError as error:
        raise ImportError("`distpatrol vae tune` needs optuna: pip install 'distpatrol[tune]'") from error
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = Path(out)
    vae = cfg.vae
    train, val = DatasetSplit(data, "train"), DatasetSplit(data, "val")
    benchmark = train.manifest["benchmark"]
    torch.set_num_threads(vae.threads)
    dev = pick_device(device)
    estimate = validation_estimate(cfg.env, train)

    def objective(trial) -> float:
        hyper = VAEHyper(**{k: trial.suggest_float(k, lo, hi, log=lg) for k, (lo, hi, lg) in SPACE.items()})
        torch.manual_seed(vae.seed)
        trainer = VAETrainer(model=VAEUNet(width=vae.width), hyper=hyper, perceptual=vae.perceptual, train=train,
                             val=val, batch_size=vae.batch_size, seed=vae.seed, device=dev, **estimate,
                             schedule=vae.lr_schedule, epochs=epochs)
        best = float("inf")
        for epoch in range(1, epochs + 1):
            trainer.train_epoch(epoch)
            mse = trainer.validate()
            best = min(best, mse)
            trial.report(mse, epoch)
            if trial.should_prune():
                raise optuna.TrialPruned()
        if log:
            log(f"[vae tune] trial {trial.number + 1}/{trials}  val MSE {best:.5f}  " +
                "  ".join(f"{k} {v:.4g}" for k, v in trial.params.items()))
        return best

    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=vae.seed),
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=1))
    study.optimize(objective, n_trials=trials)
    best = study.best_trial
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    importances = dict(optuna.importance.get_param_importances(study)) if len(complete) >= 2 else {}
    result = {"benchmark": benchmark, "trials": len(study.trials), "complete": len(complete), "epochs": epochs,
              "width": vae.width, "best_trial": best.number, "val_mse": best.value, "params": best.params}
    write_json(out / "best_params.json", result)
    write_atomic(out / "best_params.yaml", _yaml_snippet(best.params, benchmark, best.value).encode())
    write_json(out / "importances.json", importances)
    write_atomic(out / "importances.md", _importance_table(importances, best.params, benchmark).encode())
    write_atomic(out / "trials.csv", _trials_csv(study.trials).encode())
    return {**result, "importances": importances, "out": str(out)}


def _yaml_snippet(params: dict[str, float], benchmark: str, value: float) -> str:
    head = f"# best of `distpatrol vae tune` on {benchmark}: validation MSE {value:.5f}\n"
    return head + yaml.safe_dump({"vae": {k: float(v) for k, v in params.items()}}, sort_keys=False)


def _importance_table(importances: dict[str, float], params: dict[str, float], benchmark: str) -> str:
    lines = [f"# VAE-UNet tuning on {benchmark}", "", "| parameter | best | importance |", "|---|---|---|"]
    for name in SPACE:
        share = f"{importances[name]:.2f}" if name in importances else "n/a"
        lines.append(f"| {name} | {params[name]:.4g} | {share} |")
    if not importances:
        lines += ["", "Importances need at least two complete trials."]
    return "\n".join(lines) + "\n"


def _trials_csv(trials) -> str:
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(["number", "state", "value", *SPACE])
    for t in trials:
        writer.writerow([t.number, t.state.name, t.value, *(t.params.get(k) for k in SPACE)])
    return text.getvalue()
