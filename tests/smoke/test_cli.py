"""The distpatrol command line, run as a user would."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "distpatrol.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    "command",
    [(), ("simulate",), ("config",), ("config", "show"), ("config", "describe"), ("render", "benchmark"), ("bench",), ("bench", "env")],
)
def test_every_subcommand_has_help(command):
    result = run(*command, "--help")
    assert result.returncode == 0, result.stderr
    assert "usage: distpatrol" in result.stdout


def test_help_shows_defaults():
    assert "(default: 1500)" in run("bench", "env", "--help").stdout


@pytest.mark.parametrize("command", [("train",), ("evaluate",), ("vae", "train"), ("chaos", "soak")])
def test_help_states_each_default_once(command):
    """An option whose help already says its default gets no second "(default: ...)"."""
    text = " ".join(run(*command, "--help").stdout.split())
    assert not re.search(r"\(default: [^)]*\) \(default:", text)


def test_version():
    result = run("--version")
    assert result.returncode == 0 and re.fullmatch(r"distpatrol \d+\.\d+\.\d+\n", result.stdout)


def test_simulate_smoke_writes_pictures_and_summary(tmp_path):
    result = run("simulate", "--config", "configs/smoke.yaml", "-o", str(tmp_path / "sim"))
    assert result.returncode == 0, result.stderr
    assert "episode 3/3" in result.stderr
    summary = json.loads((tmp_path / "sim" / "summary.json").read_text())
    assert summary["episodes"] == 3
    assert 0.0 <= summary["coverage"]["mean"] <= 1.0
    for name in ("episode.png", "coverage.png"):
        assert (tmp_path / "sim" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (tmp_path / "sim" / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("episode,lake,seed") and len(rows) == 4


def test_config_show_resolves_presets_and_overrides():
    result = run("config", "show", "--config", "configs/algae_bloom_dynamic.yaml", "env.n_agents=6")
    assert result.returncode == 0, result.stderr
    assert "benchmark: algae_bloom" in result.stdout and "dynamic: true" in result.stdout
    assert "n_agents: 6" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("env.tau=-0.1",), "env.tau: must be in (0, 1], got -0.1"),
        (("env.n_agent=3",), "env.n_agent: unknown key"),
        (("--config", "configs/missing.yaml"), "configs/missing.yaml"),
        (("env.coverage=manhattan",), "env.coverage: must be one of"),
    ],
)
def test_config_errors_exit_2_with_one_message(args, message):
    result = run("config", "show", *args)
    assert result.returncode == 2
    assert message in result.stderr
    assert result.stdout == ""


def test_config_error_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("env:\n  n_agents: 4\n  tau: -0.1\n")
    result = run("simulate", "--config", str(bad), "-o", str(tmp_path / "never"))
    assert result.returncode == 2
    assert f"env.tau: must be in (0, 1], got -0.1 ({bad}, line 3)" in result.stderr
    assert not (tmp_path / "never").exists()


def test_bad_map_is_a_clear_error(tmp_path):
    grid = tmp_path / "lake.txt"
    grid.write_text("0 0 0\n0 1\n0 0 0\n")
    result = run("simulate", f"env.map={grid}", "-o", str(tmp_path / "never"))
    assert result.returncode == 2
    assert "line 2" in result.stderr and not (tmp_path / "never").exists()


def test_render_benchmark_writes_png(tmp_path):
    out = tmp_path / "bloom.png"
    result = run("render", "benchmark", "--benchmark", "algae_bloom", "--seed", "3", "--dynamic", "--frames", "3", "-o", str(out))
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_bench_env_prints_json_last_line():
    result = run("bench", "env", "--json", "--steps", "30", "env.batch=4")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout.strip().splitlines()[-1])
    for key in ("agent_steps_per_s", "env_steps_per_s", "batch", "n_agents", "threads", "estimator", "map"):
        assert key in data
    assert data["batch"] == 4 and data["agent_steps_per_s"] > 0


def test_train_never_overwrites_a_run_folder(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.yaml").write_text("kept: true\n")
    result = run("train", "--config", "configs/smoke.yaml", "-o", str(run_dir))
    assert result.returncode == 2 and f"--resume {run_dir}" in result.stderr
    assert (run_dir / "config.yaml").read_text() == "kept: true\n" and [p.name for p in run_dir.iterdir()] == ["config.yaml"]
