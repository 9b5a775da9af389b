"""`distpatrol vae dataset | train | tune`, run as a user would."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.dataset import SPLITS, DatasetSpec, build_dataset, read_manifest

ROOT = Path(__file__).resolve().parents[2]
TINY = ["env.map=random:3:24x32", "vae.snapshots=2", "vae.mission_steps=8", "vae.dataset_agents=3",
        "vae.width=4", "vae.threads=1", "vae.batch_size=4"]
SIZES = ["--train", "4", "--val", "2", "--test", "1", "--chunk", "2"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "distpatrol.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "data"
    result = run("vae", "dataset", "--benchmark", "shekel", *SIZES, "--workers", "2", "-o", str(out), *TINY)
    assert result.returncode == 0, result.stderr
    assert "[vae dataset] 7/7" in result.stderr and "ground truths" in result.stdout
    return out


@pytest.mark.parametrize("action", ["dataset", "train", "tune"])
def test_vae_subcommands_have_help(action):
    result = run("vae", action, "--help")
    assert result.returncode == 0 and "usage: distpatrol vae" in result.stdout


def test_dataset_in_two_processes_equals_one_in_process(data, tmp_path):
    cfg = load_config(ExperimentConfig, None, TINY)
    build_dataset(DatasetSpec.from_config(cfg, "shekel", {"train": 4, "val": 2, "test": 1}, chunk=2), tmp_path, workers=1)
    ours, theirs = read_manifest(tmp_path), read_manifest(data)
    for split in SPLITS:
        assert [c["files"] for c in ours["splits"][split]["chunks"]] == [c["files"] for c in theirs["splits"][split]["chunks"]]
    again = run("vae", "dataset", "--benchmark", "shekel", *SIZES, "-o", str(data), *TINY)
    assert again.returncode == 0, again.stderr  # finished: nothing to do
    other = run("vae", "dataset", "--benchmark", "algae_bloom", *SIZES, "-o", str(data), *TINY)
    assert other.returncode == 2 and "other settings" in other.stderr and "benchmark" in other.stderr


def test_train_then_tune(data, tmp_path):
    result = run("vae", "train", "--data", str(data), "--epochs", "1", "--device", "cpu", "-o", str(tmp_path / "run"), *TINY)
    assert result.returncode == 0, result.stderr
    assert "[vae train] epoch 1/1" in result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["best_epoch"] == 1 and Path(summary["checkpoint"]).is_file()
    pytest.importorskip("optuna")
    tuned = run("vae", "tune", "--data", str(data), "--trials", "1", "--epochs", "1", "--device", "cpu",
                "-o", str(tmp_path / "tune"), *TINY)
    assert tuned.returncode == 0, tuned.stderr
    assert "| parameter | best | importance |" in tuned.stdout and (tmp_path / "tune" / "best_params.yaml").is_file()
