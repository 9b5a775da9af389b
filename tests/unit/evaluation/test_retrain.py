"""`reproduce --train`: every model a table uses retrained by its recorded command, outputs moved, VAE-UNets first."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from distpatrol import pretrained
from distpatrol.errors import InputError


def test_a_recorded_command_writes_under_the_run_and_takes_the_retrained_vae(tmp_path):
    from distpatrol.launch.retrain import _moved, recorded_steps

    steps = recorded_steps("pretrained:x", "distpatrol vae dataset -o runs/d && distpatrol vae train --data runs/d "
                                           "-o runs/v 'env.map=a b' env.estimator_weights=pretrained:vae-algae")
    moved = {}
    first, second = (_moved(s, tmp_path / "x", moved, {"pretrained:vae-algae": "/new/vae.safetensors"}) for s in steps)
    assert first == ["vae", "dataset", "-o", str(tmp_path / "x" / "d")]
    assert second == ["vae", "train", "--data", str(tmp_path / "x" / "d"), "-o", str(tmp_path / "x" / "v"), "env.map=a b",
                      "env.estimator_weights=/new/vae.safetensors"]
    assert moved == {"runs/d": str(tmp_path / "x" / "d"), "runs/v": str(tmp_path / "x" / "v")}


def test_a_fine_tune_chain_starts_each_step_from_the_moved_output_of_the_one_before(tmp_path):
    from distpatrol.launch.retrain import _moved, recorded_steps

    steps = recorded_steps("pretrained:x", "distpatrol train -o runs/train/a train.episodes=5 && distpatrol train -o "
                                           "runs/train/a-ft agent.init_weights=runs/train/a/checkpoints/final "
                                           "run.name=runs/train/ab")
    moved = {}
    first, second = (_moved(s, tmp_path / "x", moved, {}) for s in steps)
    assert first == ["train", "-o", str(tmp_path / "x" / "a"), "train.episodes=5"]
    # a folder whose name only starts like an earlier output's is not inside it
    assert second == ["train", "-o", str(tmp_path / "x" / "a-ft"),
                      f"agent.init_weights={tmp_path / 'x' / 'a' / 'checkpoints' / 'final'}", "run.name=runs/train/ab"]


@pytest.mark.parametrize("command", ["python train.py -o runs/x", "distpatrol evaluate --policy greedy", ""])
def test_a_command_that_is_not_distpatrol_steps_with_outputs_is_refused(command):
    from distpatrol.launch.retrain import recorded_steps

    with pytest.raises(InputError, match="pretrained:x: its recorded command"):
        recorded_steps("pretrained:x", command)


@pytest.mark.long  # half a minute of child processes: after the default run (make test-long)
def test_table9_train_retrains_its_three_models_and_evaluates_them(tmp_path, monkeypatch, tiny_vae, one_torch_thread):
    from distpatrol.agents.dqn.networks import DuelingQNetwork
    from distpatrol.agents.dqn.weights import POLICY_FILE, save_network
    from distpatrol.config.load import dump_config, load_config
    from distpatrol.config.schema import ExperimentConfig
    from distpatrol.launch.envs import make_vec_env
    from distpatrol.launch.reproduce import reproduce
    from distpatrol.pretrained import ship

    monkeypatch.setattr(pretrained, "ROOT", tmp_path / "weights")
    lake, vae = tiny_vae
    cfg = load_config(ExperimentConfig, "configs/smoke.yaml", ["env.benchmark=algae_bloom", f"env.map={lake}", "backend=local",
                                                               "env.coverage=euclidean"])
    config = tmp_path / "config.yaml"
    config.write_text(dump_config(cfg))
    env = make_vec_env(cfg.env, cfg.benchmark, seed=0)
    ship("vae-algae", vae, {"kind": "vae", "command": f"distpatrol vae dataset --config {config} --benchmark algae_bloom "
         f"--train 4 --val 2 --test 2 --workers 1 -o runs/d && distpatrol vae train --config {config} --data runs/d "
         "-o runs/v --epochs 1 vae.width=2"})
    train = f"distpatrol train --config {config} -o runs/p train.episodes=2"
    for name, estimator, extra in (("algae-myopic", "myopic", ""), ("algae-vae", "vae_unet", " env.estimator=vae_unet "
                                   "env.estimator_weights=pretrained:vae-algae")):
        net = DuelingQNetwork(*env.observation_shape, "fast")
        (tmp_path / name).mkdir()
        file = save_network(net, tmp_path / name / POLICY_FILE, layout=cfg.env.observation)
        ship(name, file, {"kind": "policy", "estimator": estimator, "command": train + extra,
                          "config": yaml.safe_load(dump_config(cfg))})
    figures = reproduce("table9", cfg, tmp_path / "out", train=True)
    folder = tmp_path / "out" / "train"
    assert (folder / "vae-algae" / "v" / "vae.safetensors").is_file()
    run_config = (folder / "algae-vae" / "p" / "config.yaml").read_text()
    assert str(folder / "vae-algae" / "v" / "vae.safetensors") in run_config
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["specs"]["DRL + VAE"] == str(folder / "algae-vae" / "p")
    assert summary["specs"]["DRL + Myopic"] == str(folder / "algae-myopic" / "p")
    assert Path(summary["specs"]["DRL + VAE"]).is_dir() and set(figures["scores"]) == {
        "DRL + Myopic", "DRL + VAE", "Greedy + VAE", "Greedy + Myopic", "VRP + VAE", "NRPP + VAE", "Lawnmower + VAE"}
