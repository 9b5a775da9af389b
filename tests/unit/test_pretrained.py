"""Shipped models: `pretrained:NAME` resolves to verified weights everywhere a path is taken; a bad one is one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from distpatrol import pretrained
from distpatrol.pretrained import PretrainedError, pretrained_info, resolve_weights, ship, shipped
from distpatrol.testing.envs import make_env


@pytest.fixture
def shelf(tmp_path, monkeypatch):
    """An empty shelf of shipped models in place of the package's."""
    monkeypatch.setattr(pretrained, "ROOT", tmp_path / "weights")
    return tmp_path / "weights"


@pytest.fixture
def open_lake():
    mask = np.zeros((30, 30), dtype=bool)
    mask[1:-1, 1:-1] = True
    return mask


def _ship_policy(env, shelf, name="lake-myopic", **info):
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network

    net = DuelingQNetwork(*env.observation_shape, "fast")
    file = save_network(net, shelf.parent / POLICY_FILE, layout=env.cfg.observation)
    return ship(name, file, {"kind": "policy", "estimator": "myopic", "config": {"env": {"coverage": "graph"}}, **info})


def test_a_shipped_policy_loads_by_name(shelf, open_lake):
    from distpatrol.agents.dqn.policy import QPolicy
    from distpatrol.evaluation.policies import method_label, resolve_policy

    env = make_env(open_lake, batch=2, n_agents=2)
    _ship_policy(env, shelf, command="distpatrol train ...", figures={"score": 0.25})
    assert shipped() == ["lake-myopic"] and shipped("vae") == []
    assert pretrained_info("pretrained:lake-myopic", "policy")["figures"] == {"score": 0.25}
    policy = resolve_policy("pretrained:lake-myopic", env, seed=0, vrp_time_limit_s=0.1)
    assert isinstance(policy, QPolicy)
    env.reset()
    assert policy.act(env).shape == (2, 2)
    assert method_label("pretrained:lake-myopic", "myopic") == "drl:lake-myopic+myopic"


def test_unknown_name_lists_the_shipped_ones(shelf, open_lake):
    _ship_policy(make_env(open_lake, batch=1, n_agents=1), shelf)
    with pytest.raises(PretrainedError, match=r"pretrained:nope: no such pretrained model; shipped: lake-myopic"):
        resolve_weights("pretrained:nope", "policy")
    with pytest.raises(PretrainedError, match="no such pretrained model"):
        resolve_weights("pretrained:../weights", "policy")


def test_a_damaged_or_mismatched_model_is_refused(shelf, open_lake):
    folder = _ship_policy(make_env(open_lake, batch=1, n_agents=1), shelf)
    with pytest.raises(PretrainedError, match="is a policy model, not a vae"):
        resolve_weights("pretrained:lake-myopic", "vae")
    weights = folder / "policy.safetensors"
    weights.write_bytes(weights.read_bytes()[:-10])
    with pytest.raises(PretrainedError, match=r"pretrained:lake-myopic: damaged: .*policy.safetensors: its size or sha256 differs"):
        resolve_weights("pretrained:lake-myopic", "policy")


def test_a_plain_path_passes_through(tmp_path):
    assert resolve_weights(tmp_path / "x.safetensors", "vae") == tmp_path / "x.safetensors"
    assert resolve_weights("runs/a/vae.safetensors", "vae").name == "vae.safetensors"


def test_evaluate_takes_the_estimator_a_policy_trained_with(shelf, open_lake):
    from distpatrol.launch.evaluate import trained_estimator

    env = make_env(open_lake, batch=1, n_agents=1)
    _ship_policy(env, shelf, name="a-vae", estimator="vae_unet", estimator_weights="pretrained:vae-a")
    _ship_policy(env, shelf, name="a-myopic")
    assert trained_estimator(["greedy", "pretrained:a-vae"]) == ["env.estimator=vae_unet", "env.estimator_weights=pretrained:vae-a"]
    assert trained_estimator(["pretrained:a-myopic", "nrpp"]) == ["env.estimator=myopic"]
    assert trained_estimator(["greedy"]) == []
    with pytest.raises(PretrainedError, match="different estimators .*choose one with --estimator"):
        trained_estimator(["pretrained:a-vae", "pretrained:a-myopic"])


def test_evaluate_takes_the_coverage_model_a_policy_trained_with_unless_told(shelf, open_lake, capsys):
    from distpatrol.cli import build_parser, _method_config
    from distpatrol.launch.evaluate import trained_coverage

    env = make_env(open_lake, batch=1, n_agents=1)
    _ship_policy(env, shelf, name="a-disc", config={"env": {"coverage": "euclidean"}})
    _ship_policy(env, shelf, name="a-graph", config={"env": {"coverage": "graph"}})
    assert trained_coverage(["greedy", "pretrained:a-disc"]) == ["env.coverage=euclidean"]
    assert trained_coverage(["nrpp"]) == []
    with pytest.raises(PretrainedError, match="different coverage models .*choose one with env.coverage"):
        trained_coverage(["pretrained:a-disc", "pretrained:a-graph"])
    parse = build_parser().parse_args
    assert _method_config(parse(["evaluate", "--policy", "pretrained:a-disc"]), ["pretrained:a-disc"]).env.coverage == "euclidean"
    told = parse(["evaluate", "--policy", "pretrained:a-disc", "env.coverage=graph"])
    assert _method_config(told, ["pretrained:a-disc"]).env.coverage == "graph"


def test_cli_says_one_line_and_exits_2(shelf, capsys):
    from distpatrol.cli import main

    code = main(["evaluate", "--config", "configs/smoke.yaml", "--policy", "pretrained:missing,greedy", "--episodes", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == ["distpatrol: error: pretrained:missing: no such pretrained model; shipped: none"]


def test_models_ship_records_how_a_policy_was_made(shelf, open_lake, tmp_path):
    import json

    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
    from distpatrol.cli import main

    env = make_env(open_lake, batch=1, n_agents=2)
    checkpoint = tmp_path / "run" / "checkpoints" / "final"
    checkpoint.mkdir(parents=True)
    save_network(DuelingQNetwork(*env.observation_shape, "fast"), checkpoint / POLICY_FILE, layout="paper")
    config = tmp_path / "run" / "config.yaml"
    config.write_text("env:\n  benchmark: algae_bloom\n  n_agents: 2\n")
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"episodes": 100, "benchmark": "algae_bloom", "dynamic": False,
                                   "methods": {"greedy+myopic": {"score": {"mean": 0.27}, "r2": {"mean": 0.7}}}}))
    code = main(["models", "ship", "lake-myopic", str(tmp_path / "run"), "--kind", "policy", "--config", str(config),
                 "--command", "distpatrol train ...", "--commit", "abc1234", "--summary", str(summary)])
    assert code == 0
    info = pretrained_info("pretrained:lake-myopic", "policy")
    assert (info["estimator"], info["estimator_weights"], info["benchmark"], info["commit"]) == ("myopic", "", "algae_bloom", "abc1234")
    assert info["config"]["env"]["n_agents"] == 2 and info["figures"]["greedy+myopic"] == {"score": 0.27, "r2": 0.7}
    assert resolve_weights("pretrained:lake-myopic", "policy").read_bytes() == (checkpoint / POLICY_FILE).read_bytes()


def test_models_ship_takes_a_vaes_errors_from_a_compare_summary(shelf, tmp_path, tiny_vae, capsys):
    import json

    from distpatrol.cli import main
    from distpatrol.models.vae_checkpoint import load_vae

    _, vae = tiny_vae
    config = tmp_path / "config.yaml"
    config.write_text("env:\n  benchmark: algae_bloom\n")
    summary = tmp_path / "summary.json"
    rmse = {"p33": [0.08, 0.005], "p66": [0.05, 0.004], "p100": [0.04, 0.003]}
    r2 = {"p33": [0.7, 0.03], "p66": [0.87, 0.02], "p100": [0.92, 0.01]}
    summary.write_text(json.dumps({"episodes": 100, "benchmark": "algae_bloom", "tables": {"vae_unet": {"rmse": rmse, "r2": r2}}}))
    args = ["models", "ship", "vae-lake", str(vae), "--kind", "vae", "--config", str(config), "--command", "distpatrol vae train ...",
            "--commit", "abc1234", "--summary"]
    assert main([*args, str(summary)]) == 0
    figures = pretrained_info("pretrained:vae-lake", "vae")["figures"]
    assert figures == {"episodes": 100, "benchmark": "algae_bloom", "rmse": {"p33": 0.08, "p66": 0.05, "p100": 0.04},
                       "r2": {"p33": 0.7, "p66": 0.87, "p100": 0.92}}
    model, _ = load_vae(Path("pretrained:vae-lake"))  # as a command's Path option parses the name
    assert model.width == 2
    summary.write_text(json.dumps({"episodes": 100, "methods": {}}))
    assert main([*args, str(summary)]) == 2
    assert "not a models compare summary with a vae_unet row" in capsys.readouterr().err
