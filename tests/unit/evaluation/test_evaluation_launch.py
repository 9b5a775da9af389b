"""evaluate(): a small paired evaluation on the smoke config writes every table, plot and config."""

from __future__ import annotations

import csv
import io
import json
from itertools import combinations
from pathlib import Path

import pytest

from distpatrol.config.load import load_config, with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.evaluate import STEP_COLUMNS, SUMMARY_COLUMNS, WILCOXON_COLUMNS, evaluate

SMOKE = Path(__file__).resolve().parents[3] / "configs" / "smoke.yaml"
PNG = b"\x89PNG\r\n\x1a\n"
FILES = ("steps.csv", "summary.csv", "summary.md", "wilcoxon.csv", "mission.png", "coverage_kde.png",
         "final_scores.png", "config.yaml", "summary.json")


def planners() -> list[str]:
    """The planner baselines, when distpatrol.agents.heuristics exists."""
    try:
        from distpatrol.agents.heuristics import PLANNERS
    except ImportError:
        return []
    return list(PLANNERS)


@pytest.fixture(scope="module")
def cfg() -> ExperimentConfig:
    """The smoke config with a short VRP search."""
    return with_overrides(load_config(ExperimentConfig, SMOKE), ["evaluate.vrp_time_limit_s=0.5"])


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    """Header and rows of a CSV file."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames), list(reader)


def strict_json(path: Path):
    """Parse JSON, refusing NaN and Infinity."""
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"non-finite {c} in {path}"))


@pytest.fixture(scope="module")
def evaluated(cfg, tmp_path_factory):
    """One evaluation of random and the planners over 3 episodes."""
    out = tmp_path_factory.mktemp("eval")
    log = io.StringIO()
    methods = ["random", *planners()]
    summary = evaluate(cfg, methods, out, episodes=3, log=log)
    return out, summary, log.getvalue(), [f"{m}+myopic" for m in methods]


def test_writes_every_file(evaluated):
    out, summary, _, _ = evaluated
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in FILES:
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == PNG
    assert strict_json(out / "summary.json") == summary


def test_tables_have_their_headers_and_rows(evaluated):
    out, summary, _, labels = evaluated
    header, rows = read_csv(out / "steps.csv")
    assert tuple(header) == STEP_COLUMNS
    assert {r["method"] for r in rows} == set(labels)
    assert {(r["episode"], r["seed"]) for r in rows} == {(str(i), str(1_000_000 + i)) for i in range(3)}
    header, rows = read_csv(out / "summary.csv")
    assert tuple(header) == SUMMARY_COLUMNS
    assert [r["method"] for r in rows] == labels
    assert all(0.0 <= float(r["score_mean"]) for r in rows)
    header, rows = read_csv(out / "wilcoxon.csv")
    assert tuple(header) == WILCOXON_COLUMNS
    assert [(r["metric"], r["method_a"], r["method_b"]) for r in rows] == [
        (k, a, b) for k in ("score", "r2") for a, b in combinations(labels, 2)
    ]
    md = (out / "summary.md").read_text()
    assert "| Method | w×(ω0+ω1) | R² | mean idleness | coverage |" in md
    for label in labels:
        s = summary["methods"][label]["score"]
        assert f"| {label} | {s['mean']:.3f} ± {s['ci95']:.4f} |" in md


def test_summary_config_and_progress(evaluated, cfg):
    out, summary, log, labels = evaluated
    assert list(summary["methods"]) == labels and summary["episodes"] == 3 and set(summary["estimators"].values()) == {"myopic"}
    saved = load_config(ExperimentConfig, out / "config.yaml")
    assert saved == with_overrides(cfg, ["evaluate.episodes=3"])
    lines = log.splitlines()
    assert all(line.startswith("[evaluate] ") for line in lines)
    assert f"[evaluate] {labels[0]} 3/3 episodes" in log


def test_fleet_size_overrides_the_number_of_agents(cfg, tmp_path):
    summary = evaluate(cfg, ["random"], tmp_path, episodes=2, fleet_size=3, log=io.StringIO())
    assert summary["n_agents"] == 3
    assert load_config(ExperimentConfig, tmp_path / "config.yaml").env.n_agents == 3
    _, rows = read_csv(tmp_path / "steps.csv")
    assert max(float(r["active"]) for r in rows) == 3.0


def test_bad_methods_fail_before_running(cfg, tmp_path):
    with pytest.raises(ValueError, match="unknown method 'dqn'"):
        evaluate(cfg, ["random", "dqn"], tmp_path / "x", episodes=1, log=io.StringIO())
    with pytest.raises(ValueError, match="distinct"):
        evaluate(cfg, ["random", "random"], tmp_path / "y", episodes=1, log=io.StringIO())
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
