"""`distpatrol models compare` run as a user would: tables on stdout, files in the output folder, clear errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "distpatrol.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_models_compare_help():
    result = run("models", "compare", "--help")
    assert result.returncode == 0 and "--gp-every" in result.stdout and "(default: 100)" in result.stdout


def test_models_compare_smoke(tmp_path):
    out = tmp_path / "cmp"
    result = run("models", "compare", "--config", "configs/smoke.yaml", "--benchmark", "shekel", "--map", "random:5:24x32",
                 "--episodes", "2", "--steps", "6", "--models", "myopic,rknn,gp", "--gp-every", "100", "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert "## RMSE" in result.stdout and "| gp |" in result.stdout
    assert "[models] gp       batch 1/1 (2/2 episodes)" in result.stderr
    assert (out / "summary.json").is_file() and (out / "errors.png").is_file()


def test_models_compare_unknown_model_exits_2(tmp_path):
    result = run("models", "compare", "--config", "configs/smoke.yaml", "--models", "myopic,poly", "-o", str(tmp_path / "x"))
    assert result.returncode == 2 and "distpatrol: error:" in result.stderr and "poly" in result.stderr
