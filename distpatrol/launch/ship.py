"""`distpatrol models ship`: seal a trained policy or VAE-UNet as `pretrained:NAME`, with how it was made and what it reached."""

from __future__ import annotations

import json
import math
from pathlib import Path

from distpatrol.agents.dqn.policy import find_policy_file
from distpatrol.config.load import config_to_dict, load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.errors import InputError
from distpatrol.pretrained import ship


def ship_model(
    name: str, kind: str, source: Path, *, config: Path, command: str, commit: str, summary: Path | None = None,
) -> Path:
    """Ship the policy of a run or checkpoint folder (kind policy) or a VAE-UNet file (kind vae); returns its folder.

    `config` is the config.yaml it trained with; `summary` an evaluate summary.json (a policy) or a
    `models compare` one (a VAE-UNet) whose scores or errors become the model's figures.
    """
    weights = find_policy_file(Path(source)) if kind == "policy" else Path(source)
    if not weights.is_file():
        raise InputError(f"{source}: no weights file to ship")
    cfg = load_config(ExperimentConfig, config)
    env = cfg.env
    info = {
        "kind": kind, "benchmark": env.benchmark, "dynamic": env.dynamic, "map": env.map, "n_agents": env.n_agents,
        "command": command, "commit": commit, "config": config_to_dict(cfg),
        "figures": {} if summary is None else _figures(summary) if kind == "policy" else _vae_figures(summary),
    }
    if kind == "policy":  # evaluate takes these unless --estimator says otherwise
        info.update(estimator=env.estimator, estimator_weights=env.estimator_weights, consensus_whole_move=env.consensus_whole_move)
    return ship(name, weights, info)


def _figures(summary: Path) -> dict:
    """Each method's mean score and R² (and the episodes) from an evaluate summary.json."""
    data = json.loads(Path(summary).read_text())
    figures = {"episodes": data["episodes"], "benchmark": data["benchmark"], "dynamic": data["dynamic"]}
    for method, stats in data["methods"].items():
        figures[method] = {k: stats[k]["mean"] for k in ("score", "r2") if k in stats and math.isfinite(stats[k]["mean"])}
    return figures


def _vae_figures(summary: Path) -> dict:
    """The VAE-UNet's RMSE and R² at 33, 66 and 100 % of the mission (and the episodes) from a `models compare` summary.json."""
    data = json.loads(Path(summary).read_text())
    if "vae_unet" not in data.get("tables", {}):
        raise InputError(f"--summary {summary}: not a models compare summary with a vae_unet row")
    table = data["tables"]["vae_unet"]
    return {"episodes": data["episodes"], "benchmark": data["benchmark"],
            **{metric: {at: mean for at, (mean, _) in table[metric].items()} for metric in ("rmse", "r2")}}

