"""`distpatrol bench models`: one JSON object on the last line with every model's ms per update and the VAE rates."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
KEYS = {"ms_per_update", "vae_maps_per_s", "vae_weights", "vae_vs_gp_speedup", "samples", "samples_reached", "map"}


def test_bench_models_prints_one_json_object():
    args = ["bench", "models", "--json", "--config", "configs/smoke.yaml", "--samples", "8,24", "--missions", "1",
            "--seconds", "0.05"]
    cmd = [sys.executable, "-m", "distpatrol.cli", *args]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    report = json.loads(lines[-1])
    assert KEYS <= report.keys() and report["bench"] == "models"
    assert set(report["ms_per_update"]) == {"myopic", "rknn", "gp", "vae_unet"}
    assert all(set(by_m) == {"8", "24"} and min(by_m.values()) > 0 for by_m in report["ms_per_update"].values())
    assert all(report["samples_reached"][m] >= int(m) for m in ("8", "24"))
    assert report["vae_weights"] == "untrained" and report["torch_threads"] == 1
    assert set(report["vae_maps_per_s"]) == {"threads_1", "threads_2"}
    assert all(set(r) == {"batch_1", "batch_16"} and min(r.values()) > 0 for r in report["vae_maps_per_s"].values())
    gp, vae = report["ms_per_update"]["gp"]["24"], report["ms_per_update"]["vae_unet"]["24"]
    assert report["speedup_samples"] == 24 and abs(report["vae_vs_gp_speedup"] - gp / vae) <= 0.01 * gp / vae + 0.01
