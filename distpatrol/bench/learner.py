"""Learner throughput: double-DQN updates per second on replay-shaped samples (observations rebuilt)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from distpatrol.config.schema import LearnerConfig
from distpatrol.env.moves import N_ACTIONS
from distpatrol.env.observations import CHANNELS, plane_shape
from distpatrol.learner.learner import Learner
from distpatrol.types import Sample, SampleInfo, StepState


def synthetic_sample(batch: int, height: int, width: int, n_agents: int, trail: int, rng: np.random.Generator) -> Sample:
    """A replay Sample of random but valid compact states."""

    def state() -> StepState:
        return StepState(
            idleness=rng.integers(0, 256, (batch, height, width), dtype=np.uint8),
            estimate=rng.integers(0, 256, (batch, height, width), dtype=np.uint8),
            positions=np.stack([rng.integers(0, height, (batch, n_agents)), rng.integers(0, width, (batch, n_agents))], -1).astype(np.int16),
            active=np.ones((batch, n_agents), dtype=bool),
            trail=np.full((batch, n_agents, trail, 2), -1, dtype=np.int16),
        )

    info = SampleInfo(np.arange(batch), np.zeros(batch, np.int64), np.ones(batch, np.float32), np.ones(batch))
    return Sample(
        info=info, state=state(), next_state=state(), agent=rng.integers(0, n_agents, batch),
        action=rng.integers(0, N_ACTIONS, batch), reward=rng.random(batch, dtype=np.float32),
        discount=np.full(batch, 0.99, np.float32), version=np.zeros(batch, np.int64),
    )


def measure(
    preset: str, *, batch: int, threads: int, updates: int, device: str = "cpu", height: int = 57, width: int = 60,
    layout: str = "paper",
) -> dict:
    """Time `updates` learner steps of `preset` on `layout` planes after two warm-up steps."""
    cfg = dataclasses.replace(LearnerConfig(), batch_size=batch, threads=threads, device=device)
    nav = np.full((height, width), 255, dtype=np.uint8)
    planes = (len(CHANNELS[layout]), *plane_shape(layout, (height, width)))
    learner = Learner(config=cfg, preset=preset, input_shape=planes, navigation=nav, layout=layout)
    rng = np.random.default_rng(0)
    samples = [synthetic_sample(batch, height, width, 4, 10, rng) for _ in range(4)]
    for s in samples[:2]:
        learner.step(s)
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for i in range(updates):
        learner.step(samples[i % len(samples)])
    if learner.device.type == "cuda":
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - t0
    return {
        "updates_per_s": round(updates / elapsed, 3),
        "batch": batch,
        "preset": preset,
        "layout": layout,
        "threads": torch.get_num_threads(),
        "params": learner.online.n_params,
        "device": str(learner.device),
        "updates": updates,
    }


def bench_learner(*, batch: int = 64, threads: int = 2, updates: int = 200, paper_updates: int = 5, device: str = "cpu") -> dict:
    """The fast preset on the paper's planes and on the any-lake "window" planes, then the paper preset (few
    updates: about 1 update/s on 2 CPUs)."""
    result = {"bench": "learner", **measure("fast", batch=batch, threads=threads, updates=updates, device=device)}
    result["window"] = measure("fast", batch=batch, threads=threads, updates=updates, device=device, layout="window")
    if paper_updates > 0:
        result["paper"] = measure("paper", batch=batch, threads=threads, updates=paper_updates, device=device)
    return result
