"""`distpatrol render episode`: one episode of any method evaluate takes, as an animated GIF with a frame per step."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from distpatrol.config.schema import ExperimentConfig
from distpatrol.errors import InputError
from distpatrol.evaluation.policies import resolve_policy
from distpatrol.launch.envs import make_vec_env


def record_episode(cfg: ExperimentConfig, spec: str, out: Path, *, seed: int, fps: float) -> dict:
    """Play episode `seed` (as evaluate's episode seed) of method `spec` on one lake and write its frames to `out`."""
    from distpatrol.viz.animation import write_gif

    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise InputError(f"-o {out}: episodes are written as GIF, give a .gif file")
    env = make_vec_env(replace(cfg.env, batch=1), cfg.benchmark, seed=cfg.run.seed)
    policy = resolve_policy(spec, env, seed=cfg.evaluate.seed, vrp_time_limit_s=cfg.evaluate.vrp_time_limit_s)
    env.reset(np.array([0]), np.array([seed], dtype=np.uint64))
    frames, score = [env.frame(0)], float("nan")
    while env.active.any():
        step = env.step(policy.act(env))
        frames.append(env.frame(0))
        score = float(step.metrics["score"][0])
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(out, frames, fps=fps)
    return {"file": str(out), "frames": len(frames), "score": score, "method": spec, "seed": seed}
