"""VAE-UNet tuning: a short TPE search writes the best parameters as a config section and their importances."""

from __future__ import annotations

import json

import pytest
import yaml

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.dataset import DatasetSpec, build_dataset
from distpatrol.importance.vae_tune import SPACE, tune_vae

pytest.importorskip("optuna")

TINY = ["env.map=random:3:24x32", "vae.snapshots=2", "vae.mission_steps=8", "vae.dataset_agents=3",
        "vae.width=4", "vae.threads=1", "vae.batch_size=4"]


def test_two_trials_write_best_params_and_importances(tmp_path):
    cfg = load_config(ExperimentConfig, None, TINY)
    data = tmp_path / "data"
    build_dataset(DatasetSpec.from_config(cfg, "shekel", {"train": 3, "val": 1, "test": 0}, chunk=3), data, workers=1)
    result = tune_vae(cfg, data, tmp_path / "tune", trials=2, epochs=1, device="cpu")
    best = json.loads((tmp_path / "tune" / "best_params.json").read_text())
    assert best["trials"] == 2 and set(best["params"]) == set(SPACE) and best["val_mse"] == result["val_mse"] > 0
    for name, (low, high, _) in SPACE.items():
        assert low <= best["params"][name] <= high
    snippet = tmp_path / "tune" / "best_params.yaml"
    assert yaml.safe_load(snippet.read_text())["vae"] == pytest.approx(best["params"])
    tuned = load_config(ExperimentConfig, snippet)  # the snippet is a valid config file
    assert tuned.vae.lr == pytest.approx(best["params"]["lr"])
    importances = json.loads((tmp_path / "tune" / "importances.json").read_text())
    assert set(importances) == set(SPACE) and sum(importances.values()) == pytest.approx(1.0)
    table = (tmp_path / "tune" / "importances.md").read_text()
    assert "| parameter | best | importance |" in table and all(f"| {k} |" in table for k in SPACE)
    assert len((tmp_path / "tune" / "trials.csv").read_text().splitlines()) == 3
