"""VAE-UNet training: checkpoints usable by the env, metrics and pictures, best-epoch choice, exact resume."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from distpatrol.config.load import load_config, with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.dataset import DatasetError, DatasetSpec, build_dataset
from distpatrol.importance.optimizer_state import load_optimizer, save_optimizer
from distpatrol.importance.dataset_split import DatasetSplit
from distpatrol.importance.trainer import PAPER_LR, VAEHyper, VAETrainer, lr_factor, validation_estimate
from distpatrol.importance.vae_train import TrainingError, train_vae
from distpatrol.launch.envs import make_vec_env
from distpatrol.models.registry import make_estimator
from distpatrol.models.vae_checkpoint import load_vae, save_vae
from distpatrol.models.vae_loss import PAPER_WEIGHTS

TINY = ["env.map=random:3:24x32", "vae.snapshots=3", "vae.mission_steps=12", "vae.dataset_agents=3",
        "vae.width=4", "vae.threads=1", "vae.batch_size=4"]


@pytest.fixture(scope="module")
def cfg():
    return load_config(ExperimentConfig, None, TINY)


@pytest.fixture(scope="module")
def data(tmp_path_factory, cfg):
    root = tmp_path_factory.mktemp("data")
    build_dataset(DatasetSpec.from_config(cfg, "algae_bloom", {"train": 4, "val": 2, "test": 2}, chunk=2), root, workers=1)
    return root


@pytest.fixture(scope="module")
def run(tmp_path_factory, cfg, data):
    out = tmp_path_factory.mktemp("run")
    return out, train_vae(cfg, data, out, epochs=2, device="cpu")


def read_rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_two_epochs_write_a_checkpoint_the_env_can_use(run, cfg):
    out, result = run
    model, info = load_vae(out / "vae.safetensors")
    assert model.width == 4 and info["benchmark"] == "algae_bloom" and info["map_shape"] == [24, 32]
    assert info["epoch"] == result["best_epoch"] and info["val_mse"] == pytest.approx(result["val_mse"])
    assert info["perceptual"] == "random_conv" and info["width"] == 4
    assert info["mission_steps"] == 12  # vae.mission_steps of TINY, through the dataset
    mask = np.ones((24, 32), bool)
    estimator = make_estimator("vae_unet", mask, 2, model=model)
    estimator.update(np.array([[3], [5]]), np.array([[4], [6]]), np.array([[0.9], [0.1]]), np.ones((2, 1), bool))
    assert estimator.predict().shape == (2, 24, 32)
    env_cfg = with_overrides(cfg, ["env.estimator=vae_unet", f"env.estimator_weights={out / 'vae.safetensors'}",
                                   "env.batch=2", "env.n_agents=2"]).env
    env = make_vec_env(env_cfg)  # checks the map shape recorded in the file
    env.reset()
    assert env.estimator.name == "vae_unet"


def test_metrics_pictures_and_the_best_epoch(run):
    out, result = run
    rows = read_rows(out / "metrics.csv")
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert {"loss", "recon", "kl", "perceptual", "val_mse", "samples_per_s"} <= rows[0].keys()
    val = [float(r["val_mse"]) for r in rows]
    assert result["val_mse"] == min(val) <= val[0]
    for name in ("loss_curves.png", "examples.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "last.safetensors").is_file() and (out / "config.yaml").is_file()
    # cosine over the 2 epochs of 3 batches (12 samples, batch 4): the rate at each epoch's first batch, and the last
    assert [float(r["lr"]) for r in rows] == pytest.approx([PAPER_LR["algae_bloom"], PAPER_LR["algae_bloom"] / 2])
    last = PAPER_LR["algae_bloom"] * lr_factor("cosine", (1 + 8 / 12) / 2)
    assert json.loads((out / "optimizer.json").read_text())["param_groups"][0]["lr"] == pytest.approx(last)


def test_the_learning_rate_follows_its_schedule():
    assert [lr_factor("cosine", p) for p in (0.0, 0.5)] == [1.0, 0.5]
    assert lr_factor("cosine", 1.0) == pytest.approx(0.0, abs=1e-15) and lr_factor("cosine", 0.25) > 0.5
    assert lr_factor("constant", 0.9) == 1.0
    with pytest.raises(ValueError, match="unknown learning-rate schedule 'step'"):
        lr_factor("step", 0.5)


class _StopAt:
    """A progress bar that stops the run at the first batch of `epoch` (a run cut short)."""

    def __init__(self, epoch):
        self.epoch = epoch

    def __call__(self, name, total):
        return self

    def update(self, n, epoch, loss):
        if epoch == self.epoch:
            raise KeyboardInterrupt

    def close(self):
        pass


@pytest.mark.parametrize("schedule", ["cosine", "constant"])
def test_a_resumed_run_equals_one_straight_run(cfg, data, tmp_path, schedule):
    cfg = with_overrides(cfg, [f"vae.lr_schedule={schedule}"])
    resumed = tmp_path / "resumed"
    if schedule == "cosine":  # cut short in its last epoch, then finished
        with pytest.raises(KeyboardInterrupt):
            train_vae(cfg, data, resumed, epochs=3, device="cpu", make_progress=_StopAt(3))
        assert len(read_rows(resumed / "metrics.csv")) == 2
        with pytest.raises(TrainingError, match="other epochs"):  # its rates depend on the run's epochs
            train_vae(cfg, data, resumed, epochs=4, device="cpu")
    else:  # a constant rate: a finished run may be taken further
        train_vae(cfg, data, resumed, epochs=2, device="cpu")
    train_vae(cfg, data, resumed, epochs=3, device="cpu")
    straight = tmp_path / "straight"
    train_vae(cfg, data, straight, epochs=3, device="cpu")
    a, b = read_rows(resumed / "metrics.csv"), read_rows(straight / "metrics.csv")
    assert len(a) == len(b) == 3
    for key in ("loss", "recon", "kl", "val_mse"):
        np.testing.assert_allclose([float(r[key]) for r in a], [float(r[key]) for r in b], rtol=1e-5)
    wa, wb = load_vae(resumed / "last.safetensors")[0].state_dict(), load_vae(straight / "last.safetensors")[0].state_dict()
    for key in wa:
        torch.testing.assert_close(wa[key], wb[key], rtol=1e-4, atol=1e-6)


def test_other_settings_or_folders_are_refused(cfg, data, run, tmp_path):
    out, _ = run
    with pytest.raises(TrainingError, match="width"):
        train_vae(with_overrides(cfg, ["vae.width=8"]), data, out, epochs=3, device="cpu")
    (tmp_path / "x.txt").write_text("mine")
    with pytest.raises(TrainingError, match="not empty"):
        train_vae(cfg, data, tmp_path, epochs=1, device="cpu")
    with pytest.raises(DatasetError, match="no manifest.json"):
        train_vae(cfg, tmp_path / "nowhere", tmp_path / "run", epochs=1, device="cpu")


def test_a_run_can_start_from_another_runs_weights(cfg, data, run, tmp_path, monkeypatch):
    from distpatrol.importance import vae_train

    out, _ = run
    init = out / "vae.safetensors"
    seen = []
    original = vae_train.VAETrainer.train_epoch

    def spy(self, *args, **kwargs):
        seen.append({k: v.clone() for k, v in self.model.state_dict().items()})
        return original(self, *args, **kwargs)

    monkeypatch.setattr(vae_train.VAETrainer, "train_epoch", spy)
    taught = tmp_path / "taught"
    train_vae(cfg, data, taught, epochs=1, device="cpu", init=init)
    start, given = seen[0], load_vae(init)[0].state_dict()
    assert start.keys() == given.keys() and all(torch.equal(start[k], given[k]) for k in given)
    state = json.loads((taught / "state.json").read_text())
    assert state["settings"]["init"] == load_vae(taught / "vae.safetensors")[1]["init_sha256"]
    with pytest.raises(TrainingError, match="other init"):  # continued with no --init, or another file
        train_vae(cfg, data, taught, epochs=1, device="cpu")
    with pytest.raises(TrainingError, match="--init: .* has width 4, vae.width is 8"):
        train_vae(with_overrides(cfg, ["vae.width=8"]), data, tmp_path / "wide", epochs=1, device="cpu", init=init)
    other = save_vae(load_vae(init)[0], tmp_path / "other.safetensors", info={"map_shape": [16, 16]})
    with pytest.raises(TrainingError, match=r"--init: .* was trained on \[16, 16\] maps, the dataset's are \[24, 32\]"):
        train_vae(cfg, data, tmp_path / "elsewhere", epochs=1, device="cpu", init=other)
    with pytest.raises(TrainingError, match="--init: no VAE-UNet weights"):
        train_vae(cfg, data, tmp_path / "none", epochs=1, device="cpu", init=tmp_path / "missing.safetensors")


def test_validation_scores_the_workers_estimate(cfg, data, run, tmp_path):
    out, _ = run
    train, val = DatasetSplit(data, "train"), DatasetSplit(data, "val")
    assert validation_estimate(cfg.env, train) == {"samples": 16, "keep_measured": True}  # static, noise-free data
    assert validation_estimate(with_overrides(cfg, ["env.vae_samples=3", "env.vae_keep_measured=false"]).env, train) == {
        "samples": 3, "keep_measured": False}
    assert load_vae(out / "vae.safetensors")[1]["val_estimate"] == {"samples": 16, "keep_measured": True}
    model = load_vae(out / "vae.safetensors")[0]
    obs, truth = val.batch(np.arange(len(val)))
    water = val.mask
    scores = {}
    for samples, keep in ((1, False), (16, False), (16, True)):
        trainer = VAETrainer(model=model, hyper=VAEHyper.resolve(cfg.vae, "algae_bloom"), perceptual=cfg.vae.perceptual,
                             train=train, val=val, batch_size=64, seed=0, device=torch.device("cpu"), samples=samples,
                             keep_measured=keep)
        estimate = trainer.predict(obs, generator_seed=0)
        measured = obs[:, 0] > 0
        assert measured.any()
        if keep:  # measured cells score their measured value
            np.testing.assert_array_equal(estimate[measured], obs[:, 1][measured])
        else:
            assert not np.array_equal(estimate[measured], obs[:, 1][measured])
        scores[samples, keep] = trainer.validate()
        assert scores[samples, keep] == pytest.approx(float(((estimate - truth) ** 2)[:, water].mean()), rel=1e-5)
    assert len(set(scores.values())) == 3
    with pytest.raises(TrainingError, match="other estimate"):  # best epochs scored on another estimate
        train_vae(with_overrides(cfg, ["env.vae_samples=1"]), data, out, epochs=2, device="cpu")


def test_null_hyper_parameters_take_table_3(cfg):
    assert VAEHyper.resolve(cfg.vae, "shekel") == VAEHyper(PAPER_LR["shekel"], *PAPER_WEIGHTS["shekel"])
    assert VAEHyper.resolve(cfg.vae, "algae_bloom_dynamic") == VAEHyper(2.8e-3, *PAPER_WEIGHTS["algae_bloom"])
    given = with_overrides(cfg, ["vae.lr=0.01", "vae.kl_weight=0.5"]).vae
    assert VAEHyper.resolve(given, "shekel") == VAEHyper(0.01, 3.42, 0.5, 4.23)


def test_optimizer_state_round_trips_without_pickle(tmp_path):
    torch.manual_seed(0)
    params = [torch.nn.Parameter(torch.randn(3, 2)), torch.nn.Parameter(torch.randn(4))]
    opt = torch.optim.Adam(params, lr=0.01, betas=(0.8, 0.9))
    for _ in range(3):
        opt.zero_grad()
        sum((p**2).sum() for p in params).backward()
        opt.step()
    save_optimizer(opt, tmp_path / "o.safetensors", tmp_path / "o.json")
    other = torch.optim.Adam([torch.nn.Parameter(p.detach().clone()) for p in params], lr=1.0)
    load_optimizer(other, tmp_path / "o.safetensors", tmp_path / "o.json")
    a, b = opt.state_dict(), other.state_dict()
    assert b["param_groups"][0]["lr"] == 0.01 and tuple(b["param_groups"][0]["betas"]) == (0.8, 0.9)
    for i in a["state"]:
        for key, value in a["state"][i].items():
            torch.testing.assert_close(b["state"][i][key], value)
