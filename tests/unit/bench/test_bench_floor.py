"""`distpatrol bench floor`: the VAE-UNet's error on a static algae dataset against the oracle that knows each lake's parameters."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from distpatrol.bench.floor import bench_floor
from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.dataset import DatasetError, DatasetSpec, build_dataset
from distpatrol.models.vae_checkpoint import save_vae
from distpatrol.models.vae_unet import VAEUNet

ROOT = Path(__file__).resolve().parents[3]
TINY = ["env.map=random:3:24x32", "vae.snapshots=2", "vae.mission_steps=8", "vae.dataset_agents=3"]


def floor(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "distpatrol.cli", "bench", "floor", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("floor")
    cfg = load_config(ExperimentConfig, None, TINY)
    for benchmark in ("algae_bloom", "shekel"):
        build_dataset(DatasetSpec.from_config(cfg, benchmark, {"train": 1, "val": 1, "test": 6}, chunk=3), root / benchmark, workers=1)
    authors = load_config(ExperimentConfig, None, [*TINY, "benchmark.algae_model=reference"])
    build_dataset(DatasetSpec.from_config(authors, "algae_bloom", {"train": 1, "val": 1, "test": 2}, chunk=3), root / "reference", workers=1)
    return root, save_vae(VAEUNet(width=4), root / "vae.safetensors")


def test_bench_floor_prints_one_json_object_with_the_oracle_below_an_untrained_vae(files):
    root, vae = files
    result = floor("--data", str(root / "algae_bloom"), "--vae", str(vae), "--step", "8", "--draws", "8", "--json")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    report = json.loads(lines[0])
    assert report["bench"] == "floor" and report["ground_truths"] == 6 and report["step"] == 8 and report["fraction"] == 1.0
    assert 0 < report["rmse"]["oracle"] < report["rmse"]["vae_unet"]
    bands = report["bands"]
    assert [b["from"] for b in bands] == [0, 1, 3, 6, 10, 15] and bands[-1]["to"] is None
    assert bands[0]["mse"] == {"vae_unet": 0.0, "oracle": 0.0}  # measured cells keep their value
    for name in ("vae_unet", "oracle"):
        assert sum(b["share"][name] for b in bands) == pytest.approx(1.0)


def test_bench_floor_names_what_is_wrong(files):
    root, vae = files
    with pytest.raises(DatasetError, match="static algae_bloom datasets only"):
        bench_floor(root / "shekel", vae, progress=False)
    with pytest.raises(DatasetError, match="algae_model=reference; the floor needs the paper's generator"):
        bench_floor(root / "reference", vae, progress=False)
    with pytest.raises(DatasetError, match=r"no snapshot at step 5; its snapshots are at steps \[4, 8\]"):
        bench_floor(root / "algae_bloom", vae, step=5, progress=False)
    with pytest.raises(FileNotFoundError, match="no VAE-UNet weights"):
        bench_floor(root / "algae_bloom", root / "none.safetensors", step=8, draws=1, progress=False)
