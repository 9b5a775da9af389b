"""backend: local end to end: train, checkpoint, report, and resume-free determinism of the loop."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from distpatrol.config.load import load_config
from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.local import train_local

ROOT = Path(__file__).resolve().parents[2]


def smoke(*overrides: str) -> ExperimentConfig:
    return load_config(ExperimentConfig, ROOT / "configs" / "smoke.yaml", overrides)


def test_train_command_writes_checkpoints_curve_and_report(tmp_path):
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "distpatrol.cli", "train", "--config", "configs/smoke.yaml", "learner.steps=50", "train.episodes=1000", "-o", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600, check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "[train]" in result.stderr and "[evaluate]" in result.stderr
    assert (out / "checkpoints" / "final" / "policy.safetensors").is_file()
    report = (out / "report.md").read_text()
    assert "| greedy+myopic |" in report and "| nrpp+myopic |" in report and "drl:final+myopic" in report
    assert (out / "training.png").read_bytes()[:4] == b"\x89PNG"
    log = json.loads((out / "train_log.json").read_text())
    assert log["updates"] and log["updates"][-1]["updates"] <= 50
    state = json.loads((out / "checkpoints" / "final" / "state.json").read_text())
    assert state["updates"] == 50 and "policy_rng" in state["counters"]["workers"][0]


def test_learning_steps_happen_and_evaluations_are_recorded(tmp_path):
    calls = []

    def fake_eval(cfg, net):
        calls.append(sum(float(p.detach().sum()) for p in net.parameters()))
        return {"score": 0.5, "r2": 0.0, "coverage": 1.0, "mean_idleness": 0.5}

    record = train_local(smoke("train.episodes=6", "train.eval_every=2"), tmp_path, evaluate=fake_eval)
    assert len(record.episodes) >= 6 and len(record.evaluations) == len(calls) >= 3
    assert record.updates and record.updates[-1]["updates"] > 0
    assert len(set(calls)) > 1  # the weights changed between evaluations


def test_same_seed_same_training(tmp_path):
    torch.use_deterministic_algorithms(True, warn_only=True)
    a = train_local(smoke("learner.steps=30"), tmp_path / "a")
    b = train_local(smoke("learner.steps=30"), tmp_path / "b")
    assert [e["score"] for e in a.episodes] == [e["score"] for e in b.episodes]
    wa = load_file(str(tmp_path / "a" / "checkpoints" / "final" / "policy.safetensors"))
    wb = load_file(str(tmp_path / "b" / "checkpoints" / "final" / "policy.safetensors"))
    assert wa.keys() == wb.keys()
    for key in wa:
        assert torch.equal(wa[key], wb[key]), key


def test_deadlocking_rate_limits_are_rejected_before_anything_starts(tmp_path):
    from distpatrol.config.errors import ConfigError

    with pytest.raises(ConfigError, match="replay.error_buffer"):
        train_local(smoke("replay.samples_per_insert=1.0", "replay.error_buffer=1.0"), tmp_path)
    assert not list(tmp_path.iterdir())


def test_resume_continues_the_learner_the_schedule_and_the_log(tmp_path):
    first = train_local(smoke("train.episodes=4", "train.checkpoint_every=2"), tmp_path)
    state = json.loads((first.final_checkpoint / "state.json").read_text())
    held = json.loads((tmp_path / "train_log.json").read_text())["replay"]
    log = io.StringIO()
    again = train_local(smoke("train.episodes=8", "train.checkpoint_every=2"), tmp_path, resume=first.final_checkpoint, log=log)
    # the replay buffer comes back as it was, not empty, and goes on counting
    assert f"replay restored from {tmp_path / 'replay' / 'final'}: {held['size']} transitions" in log.getvalue()
    assert json.loads((tmp_path / "train_log.json").read_text())["replay"]["inserted"] > held["inserted"] > 0
    assert sorted(p.name for p in (tmp_path / "replay").iterdir()) == ["episode_000008", "final"]  # the newest two
    resumed = json.loads((again.final_checkpoint / "state.json").read_text())
    assert resumed["counters"]["episodes"] >= 8 and resumed["updates"] > state["updates"]
    assert [e["episode"] for e in again.episodes] == list(range(1, len(again.episodes) + 1))
    assert again.episodes[:4] == first.episodes[:4]  # the log carries on from the checkpoint
    started = resumed["counters"]["workers"][0]["episodes_started"]
    assert started > state["counters"]["workers"][0]["episodes_started"]



def test_a_run_stopped_at_update_100_and_resumed_is_bitwise_the_run_never_stopped(tmp_path):
    from distpatrol.replay.snapshot import read_snapshot

    common = ("train.workers=2", "train.episodes=100000", "train.eval_every=100000", "train.checkpoint_every=100000")
    whole = train_local(smoke(*common, "learner.steps=200"), tmp_path / "whole").final_checkpoint
    cut = train_local(smoke(*common, "learner.steps=100"), tmp_path / "cut").final_checkpoint
    assert 100 <= json.loads((cut / "state.json").read_text())["updates"] < 200
    again = train_local(smoke(*common, "learner.steps=200"), tmp_path / "cut", resume=cut).final_checkpoint
    # weights, target, optimizer moments and step counts
    for name in ("policy.safetensors", "target.safetensors", "optimizer.safetensors"):
        a, b = load_file(str(whole / name)), load_file(str(again / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
    # counters, schedules and every RNG (torch's, each worker's policy, lakes and noise), as saved
    state_a, state_b = (json.loads((c / "state.json").read_text()) for c in (whole, again))
    assert state_a == state_b and state_a["updates"] >= 200
    a, b = (np.load(c / "arrays.npz") for c in (whole, again))
    assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    # the replay buffer, its priorities and its sampling RNG
    ra, rb = read_snapshot(tmp_path / "whole" / "replay" / "final"), read_snapshot(tmp_path / "cut" / "replay" / "final")
    assert ra.meta == rb.meta and ra.arrays.keys() == rb.arrays.keys()
    assert all(np.array_equal(ra.arrays[k], rb.arrays[k]) for k in ra.arrays)


def test_a_resumed_run_with_online_vae_training_is_bitwise_the_run_never_stopped(tmp_path):
    """Worker VAE weights and versions, the learner's VAE, Adam moments, example ring, RNG and counters all carry over."""
    from distpatrol.maps import load_lake
    from distpatrol.models.vae_checkpoint import save_vae
    from distpatrol.models.vae_unet import VAEUNet

    torch.manual_seed(0)
    weights = save_vae(VAEUNet(width=2), tmp_path / "vae.safetensors", info={"map_shape": list(load_lake("random:7:32x32").mask.shape)})
    common = (
        "train.workers=2", "train.episodes=100000", "train.eval_every=100000", "train.checkpoint_every=100000",
        "replay.min_size=16", "learner.batch_size=8", "env.estimator=vae_unet", f"env.estimator_weights={weights}",
        "vae.online=true", "vae.examples_every=2", "vae.online_every=2", "vae.online_batch=4", "vae.online_buffer=8",
        "vae.weights_every=2", "vae.perceptual=none", "vae.threads=1",
    )
    whole = train_local(smoke(*common, "learner.steps=60"), tmp_path / "whole", log=io.StringIO()).final_checkpoint
    cut = train_local(smoke(*common, "learner.steps=30"), tmp_path / "cut", log=io.StringIO()).final_checkpoint
    at_cut = json.loads((cut / "state.json").read_text())
    # the cut falls where the workers hold published VAE weights and the learner's ring has wrapped
    assert at_cut["vae"]["version"] > 0 and at_cut["vae"]["examples_received"] > 8
    assert all(w["state"]["vae.version"] == at_cut["vae"]["version"] for w in at_cut["counters"]["workers"])
    again = train_local(smoke(*common, "learner.steps=60"), tmp_path / "cut", resume=cut, log=io.StringIO()).final_checkpoint
    # the learner's VAE weights, its Adam moments and its example ring, besides the Q-network's files
    for name in ("vae.safetensors", "vae_optimizer.safetensors", "vae_examples.safetensors", "policy.safetensors",
                 "optimizer.safetensors"):
        a, b = load_file(str(whole / name)), load_file(str(again / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
    # counters, VAE versions and RNGs of learner and workers; every worker array, its VAE-UNet weights included
    state_a, state_b = (json.loads((c / "state.json").read_text()) for c in (whole, again))
    assert state_a == state_b and state_a["vae"]["updates"] > at_cut["vae"]["updates"]
    a, b = (np.load(c / "arrays.npz") for c in (whole, again))
    assert any(k.startswith("1/vae.") for k in a.files) and any(k.startswith("0/env.estimator._generator") for k in a.files)
    assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
