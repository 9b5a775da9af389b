"""`distpatrol reproduce`: a table's four rows from shipped models, ours beside the paper's, margins and p-values."""

from __future__ import annotations

import json

import pytest

from distpatrol import pretrained
from distpatrol.pretrained import ship


@pytest.fixture
def table9_shelf(tmp_path, monkeypatch, tiny_vae):
    """Untrained stand-ins for table 9's three models, shipped on a shelf of their own, on the tests' small lake."""
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
    from distpatrol.config.load import load_config
    from distpatrol.config.schema import ExperimentConfig
    from distpatrol.launch.envs import make_vec_env

    monkeypatch.setattr(pretrained, "ROOT", tmp_path / "weights")
    lake, vae = tiny_vae
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["env.benchmark=algae_bloom", f"env.map={lake}"])
    env = make_vec_env(cfg.env, cfg.benchmark, seed=0)
    for name, estimator, weights in (("algae-myopic", "myopic", ""), ("algae-vae", "vae_unet", "pretrained:vae-algae")):
        net = DuelingQNetwork(len(env.channels), env.height, env.width, "fast")
        (tmp_path / name).mkdir()
        file = save_network(net, tmp_path / name / POLICY_FILE, layout=cfg.env.observation)
        ship(name, file, {"kind": "policy", "estimator": estimator, "estimator_weights": weights})
    ship("vae-algae", vae, {"kind": "vae"})
    return cfg


def test_table9_writes_its_four_rows_beside_the_papers(table9_shelf, tmp_path, one_torch_thread):
    from distpatrol.launch.reproduce import ROWS, reproduce

    figures = reproduce("table9", table9_shelf, tmp_path / "out", quick=False)
    assert figures["table"] == "table9" and figures["episodes"] == 2 and list(figures["scores"]) == list(ROWS)
    assert all(0.0 < s < 2.0 for s in figures["scores"].values())
    vae, greedy_vae, myopic = (figures["scores"][r] for r in ("DRL + VAE", "Greedy + VAE", "DRL + Myopic"))
    assert figures["drl_vae_vs_greedy_vae"] == pytest.approx(vae / greedy_vae - 1.0)
    assert figures["drl_vae_vs_drl_myopic"] == pytest.approx(vae / myopic - 1.0)
    assert 0.0 <= figures["drl_vae_vs_greedy_vae_p"] <= 1.0
    text = (tmp_path / "out" / "table9.md").read_text()
    assert "| DRL + VAE |" in text and "0.401 ± 0.0030" in text and "-6.5%" in text and "-5.4%" in text
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["estimators"] == {r: est for r, (_, est) in ROWS.items()}
    assert summary["specs"]["DRL + VAE"] == "pretrained:algae-vae" and summary["specs"]["Greedy + VAE"] == "greedy"
    r2 = {row: summary["methods"][row]["r2"]["mean"] for row in ("Greedy + VAE", "Greedy + Myopic")}
    assert r2["Greedy + VAE"] != r2["Greedy + Myopic"]  # the same planner on two importance maps
    assert (tmp_path / "out" / "mission.png").stat().st_size > 0
    assert json.loads((tmp_path / "out" / "table9.json").read_text()) == figures


def test_a_missing_model_is_one_line_before_any_episode(tmp_path, monkeypatch, capsys):
    from distpatrol.cli import main

    monkeypatch.setattr(pretrained, "ROOT", tmp_path / "weights")
    code = main(["reproduce", "table8", "--quick", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and not (tmp_path / "out").exists()
    assert err == ["distpatrol: error: table8 needs pretrained:wqp-myopic, pretrained:wqp-vae, pretrained:vae-wqp, "
                   "not shipped; shipped: none"]


def test_table4_scores_the_four_models_on_the_same_missions(table9_shelf, tmp_path, one_torch_thread, capsys):
    from distpatrol.cli import main
    from distpatrol.config.load import dump_config
    from distpatrol.launch.reproduce import ERROR_MODELS

    config = tmp_path / "config.yaml"
    config.write_text(dump_config(table9_shelf))
    assert main(["reproduce", "table4", "--config", str(config), "--quick", "--json", "-o", str(tmp_path / "out")]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["table"] == "table4" and figures["episodes"] == 16 and list(figures["rmse"]) == list(ERROR_MODELS)
    rmse = figures["rmse"]
    assert all(len(r) == 3 and all(0.0 < v < 1.0 for v in r) for r in rmse.values())
    assert figures["vae_vs_gp"] == pytest.approx([v / g - 1.0 for v, g in zip(rmse["vae_unet"], rmse["gp"])])
    text = (tmp_path / "out" / "table4.md").read_text()
    assert "| gp | " in text and "0.107 ± 0.013" in text and "-28.0%" in text and "pretrained:vae-algae" in text
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["episodes"] == 16 and summary["benchmark"] == "algae_bloom"


def test_the_command_offers_every_table_and_only_those():
    from distpatrol.cli import build_parser
    from distpatrol.launch.reproduce import ERROR_TABLES, TABLES

    (reproduce,) = [a for a in build_parser()._subparsers._group_actions[0].choices["reproduce"]._actions if a.dest == "name"]
    assert tuple(reproduce.choices) == (*ERROR_TABLES, *TABLES)
