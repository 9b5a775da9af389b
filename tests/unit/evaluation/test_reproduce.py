"""`distpatrol reproduce`: a table's four rows from shipped models and the baselines, ours beside the paper's, margins and p-values."""

from __future__ import annotations

import json

import pytest
import yaml

from distpatrol import pretrained
from distpatrol.pretrained import ship


@pytest.fixture
def table9_shelf(tmp_path, monkeypatch, tiny_vae):
    """Untrained stand-ins for tables 8 and 9's six models, shipped on a shelf of their own, on the tests' small lake."""
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
    from distpatrol.config.load import dump_config, load_config
    from distpatrol.config.schema import ExperimentConfig
    from distpatrol.launch.envs import make_vec_env

    monkeypatch.setattr(pretrained, "ROOT", tmp_path / "weights")
    lake, vae = tiny_vae
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["env.benchmark=algae_bloom", f"env.map={lake}",
                                                               "env.coverage=euclidean"])
    env = make_vec_env(cfg.env, cfg.benchmark, seed=0)
    trained = yaml.safe_load(dump_config(cfg))
    for bench in ("algae", "wqp"):
        for name, estimator, weights in ((f"{bench}-myopic", "myopic", ""), (f"{bench}-vae", "vae_unet", f"pretrained:vae-{bench}")):
            net = DuelingQNetwork(*env.observation_shape, "fast")
            (tmp_path / name).mkdir()
            file = save_network(net, tmp_path / name / POLICY_FILE, layout=cfg.env.observation)
            ship(name, file, {"kind": "policy", "estimator": estimator, "estimator_weights": weights, "config": trained})
        ship(f"vae-{bench}", vae, {"kind": "vae"})
    return cfg


def test_table9_writes_its_four_rows_beside_the_papers_and_the_baselines(table9_shelf, tmp_path, one_torch_thread):
    from distpatrol.launch.reproduce import BASELINES, METHODS, reproduce

    figures = reproduce("table9", table9_shelf, tmp_path / "out", quick=False)
    assert figures["table"] == "table9" and figures["episodes"] == 2 and list(figures["scores"]) == list(METHODS)
    assert all(0.0 < s < 2.0 for s in figures["scores"].values())
    vae, greedy_vae, myopic = (figures["scores"][r] for r in ("DRL + VAE", "Greedy + VAE", "DRL + Myopic"))
    assert figures["drl_vae_vs_greedy_vae"] == pytest.approx(vae / greedy_vae - 1.0)
    assert figures["drl_vae_vs_drl_myopic"] == pytest.approx(vae / myopic - 1.0)
    assert 0.0 <= figures["drl_vae_vs_greedy_vae_p"] <= 1.0
    text = (tmp_path / "out" / "table9.md").read_text()
    assert "| DRL + VAE |" in text and "0.401 ± 0.0030" in text and "-6.5%" in text and "-5.4%" in text
    assert all(f"| {row} |" in text for row in BASELINES) and "| – |" in text  # no values in the paper's table
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["estimators"] == {r: est for r, (_, est) in METHODS.items()}
    assert summary["specs"]["VRP + VAE"] == "vrp" and summary["specs"]["Lawnmower + VAE"] == "lawnmower"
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


def test_a_policy_trained_under_another_coverage_model_is_refused(table9_shelf, tmp_path, monkeypatch):
    from dataclasses import replace

    from distpatrol.launch import reproduce as module
    from distpatrol.pretrained import PretrainedError

    monkeypatch.setitem(module.TABLES, "table9", replace(module.TABLES["table9"], coverage="graph"))
    with pytest.raises(PretrainedError, match="pretrained:algae-myopic trained with env.coverage=euclidean, table9 "
                                              "patrols with env.coverage=graph"):
        module.reproduce("table9", table9_shelf, tmp_path / "out")
    assert not (tmp_path / "out").exists()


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
    from distpatrol.launch.reproduce import ERROR_TABLES, FIGURES, TABLES

    (reproduce,) = [a for a in build_parser()._subparsers._group_actions[0].choices["reproduce"]._actions if a.dest == "name"]
    assert tuple(reproduce.choices) == (*ERROR_TABLES, *TABLES, *FIGURES)


def test_fig13_finds_when_each_mission_converged_on_both_benchmarks(table9_shelf, tmp_path, one_torch_thread):
    from distpatrol.launch.reproduce import CONVERGED, ROWS, SOONER, reproduce

    figures = reproduce("fig13", table9_shelf, tmp_path / "out")
    assert figures["table"] == "fig13" and figures["converged_within"] == CONVERGED
    assert list(figures["benchmarks"]) == ["shekel", "algae_bloom"]
    steps = table9_shelf.env.max_distance / table9_shelf.env.movement_length
    for got in figures["benchmarks"].values():
        assert list(got["steps"]) == list(ROWS)
        assert all(0 < mean <= steps * 1.5 for mean, _ in got["steps"].values())
        for key, a, b in SOONER:
            assert got[key] == pytest.approx(got["steps"][a][0] / got["steps"][b][0] - 1.0)
            assert 0.0 <= got[f"{key}_p"] <= 1.0
    text = (tmp_path / "out" / "fig13.md").read_text()
    assert "| DRL + VAE against DRL + Myopic | algae_bloom |" in text and "-30%" in text
    assert (tmp_path / "out" / "fig13.png").stat().st_size > 0


def test_steps_within_is_the_first_step_close_to_the_final_value():
    import numpy as np

    from distpatrol.evaluation.stats import steps_within

    values = np.array([[0.0, 0.5, 0.96, 0.9, 1.0, np.nan], [0.0, 2.0, 1.9, 2.0, 2.0, 2.0]])
    assert steps_within(values, np.array([1.0, 2.0]), 0.05).tolist() == [2, 1]


def test_fleet_compares_drl_and_greedy_with_the_vae_at_every_size(table9_shelf, tmp_path, monkeypatch, one_torch_thread):
    from distpatrol.launch import reproduce as module

    monkeypatch.setattr(module, "FLEET_SIZES", (2, 3))
    figures = module.reproduce("fleet", table9_shelf, tmp_path / "out")
    assert figures["sizes"] == [2, 3] and list(figures["scores"]) == list(module.FLEET_ROWS)
    drl, greedy = (figures["scores"][row] for row in module.FLEET_ROWS)
    assert len(drl) == len(greedy) == 2 and drl != greedy
    assert figures["drl_vae_vs_greedy_vae"] == pytest.approx([d / g - 1.0 for d, g in zip(drl, greedy)])
    text = (tmp_path / "out" / "fleet.md").read_text()
    assert "| 3 | " in text and "pretrained:algae-vae" in text
    assert (tmp_path / "out" / "fleet.png").stat().st_size > 0
