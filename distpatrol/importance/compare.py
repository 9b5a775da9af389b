"""The paired model comparison of paper §5.2: one NRPP fleet per episode, its sample stream replayed into every model."""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from distpatrol.agents.heuristics.nrpp import NRPPlanner
from distpatrol.benchmarks import configured_ground_truth
from distpatrol.config.schema import ExperimentConfig
from distpatrol.core import Estimator
from distpatrol.env.patrolling import VecPatrolEnv
from distpatrol.maps import load_lake

#: Mission fractions of Tables 4-6 ("Error 33 %, 66 %, 100 %").
FRACTIONS = (0.33, 0.66, 1.0)
#: Lower clip of the weighted-RMSE weights clip(omega1, floor, 1) (spec §7.1, as env.metrics).
WEIGHT_FLOOR = 0.1
#: Per-step error metrics, in CSV order.
ERRORS = ("rmse", "weighted_rmse", "r2")


class StreamRecorder:
    """An Estimator that keeps a copy of every update and predicts zeros: the fleet's sample stream.

    The NRPP fleet ignores the estimate, so the env can run on it and the models get the stream later.
    """

    name = "recorder"

    def __init__(self, mask: np.ndarray, batch: int):
        self.updates: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        """(rows, cols, values, valid) of every update since the last `clear`, (B, K) each."""
        self._zeros = np.zeros((batch, *np.shape(mask)), dtype=np.float32)

    def clear(self) -> None:
        """Forget the recorded updates."""
        self.updates = []

    def reset(self, index: np.ndarray) -> None:
        """Nothing to forget: `clear` starts a new recording."""

    def update(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        """Keep a copy of this step's samples."""
        self.updates.append((rows.copy(), cols.copy(), values.astype(np.float32), valid.copy()))

    def predict(self) -> np.ndarray:
        """Zeros (B, H, W)."""
        return self._zeros


@dataclass(frozen=True)
class Recording:
    """One batch of missions: what the fleet sampled at each step and the ground truth after it."""

    seeds: np.ndarray
    """(B,) uint64 episode seeds."""
    mask: np.ndarray
    """(H, W) water."""
    updates: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    """Per step t = 0..T (0 = the start cells at reset): rows, cols, values, valid, (B, K) each."""
    truth: np.ndarray
    """(T + 1, B, n_water) float32 ground truth over water after each step; (1, B, n_water) when static."""
    lengths: np.ndarray
    """(B,) int: fleet steps of each mission (until its fleet stopped, or the step cap)."""

    @property
    def steps(self) -> int:
        """T, the longest mission."""
        return len(self.updates) - 1

    def truth_at(self, t: int) -> np.ndarray:
        """(B, n_water) ground truth after step t."""
        return self.truth[min(t, len(self.truth) - 1)]


def build_fleet(cfg: ExperimentConfig, batch: int, *, seed: int) -> tuple[VecPatrolEnv, NRPPlanner]:
    """B lakes of cfg.env with its ground truth, a StreamRecorder as the env's estimator, and NRPP agents."""
    env_cfg = dataclasses.replace(cfg.env, batch=batch)
    lake = load_lake(env_cfg.map, cell_size_m=env_cfg.cell_size_m)
    truth = configured_ground_truth(env_cfg, cfg.benchmark, lake.mask)
    env = VecPatrolEnv(env_cfg, lake, truth, StreamRecorder(lake.mask, batch), seed=seed)
    return env, NRPPlanner(env, seed=seed)


def record_missions(env: VecPatrolEnv, planner: NRPPlanner, seeds: np.ndarray, *, max_steps: int | None = None) -> Recording:
    """Run one mission in each lake (episode seeds `seeds`) until every fleet stopped or `max_steps` steps."""
    recorder = env.estimator
    if not isinstance(recorder, StreamRecorder):
        raise TypeError("record_missions needs an env built by build_fleet (a StreamRecorder estimator)")
    index = np.arange(env.batch)
    recorder.clear()
    env.reset(index, seeds=np.asarray(seeds, dtype=np.uint64))
    planner.reset(index)
    mask = env.mask
    truths = [env.ground_truth.field[:, mask].copy()]
    lengths = np.zeros(env.batch, dtype=np.int64)
    running = np.ones(env.batch, dtype=bool)
    t = 0
    while running.any() and (max_steps is None or t < max_steps):
        out = env.step(planner.act(env))
        t += 1
        lengths[running] = t
        running &= ~out.episode_done
        if env.ground_truth.dynamic:
            truths.append(env.ground_truth.field[:, mask].copy())
    return Recording(np.asarray(seeds, dtype=np.uint64), mask.copy(), list(recorder.updates), np.stack(truths), lengths)


def table_steps(lengths: np.ndarray, fractions=FRACTIONS) -> np.ndarray:
    """(E, F) int: the step at each fraction of each mission, round-half-up of fraction x length, at least 1."""
    lengths = np.asarray(lengths, dtype=np.float64)
    return np.maximum(1, np.floor(np.multiply.outer(lengths, fractions) + 0.5)).astype(np.int64)


def map_errors(
    estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray, *, floor: float = WEIGHT_FLOOR
) -> dict[str, np.ndarray]:
    """RMSE, weighted RMSE and R² (B,) of estimates (B, H, W) against the truth over water (B, n_water).

    weighted_rmse = sqrt(sum c e² / sum c) with c = clip(omega1, floor, 1); R² = 1 - SSE / SST with
    the truth as the reference (NaN for a flat truth).
    """
    err2 = (estimate[:, mask].astype(np.float64) - truth) ** 2
    weights = np.clip(truth, floor, 1.0)
    sse = err2.sum(axis=1)
    sst = ((truth - truth.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
    return {
        "rmse": np.sqrt(err2.mean(axis=1)),
        "weighted_rmse": np.sqrt((weights * err2).sum(axis=1) / weights.sum(axis=1)),
        "r2": 1.0 - sse / np.where(sst > 1e-12, sst, np.nan),
    }


@dataclass
class ModelTrace:
    """What one model did on one Recording."""

    errors: dict[str, np.ndarray]
    """Metric of ERRORS -> (B, T + 1) after each step; NaN after the mission's end."""
    samples: np.ndarray
    """(B, T + 1) int: samples the model had been given for each lake by the end of each step."""
    timings: list[tuple[int, float, int, float]] = field(default_factory=list)
    """(step, mean samples M of the timed lakes, lakes, ms of update + predict per lake) of each fresh prediction."""
    digest: str = ""
    """blake2b of every valid sample handed to the model, per step and lake: equal digests = identical streams."""
    wall_s: float = 0.0
    """Seconds spent in the model's update and predict calls."""


def replay(make: Callable[[int], Estimator], rec: Recording, *, every: int = 1, floor: float = WEIGHT_FLOOR) -> ModelTrace:
    """Feed the recorded stream to a model built by make(batch) and score its estimate after every step.

    every = 1: one model for the B lakes, updated and asked every step, timed per step (per-lake time
    = the call's time / lakes still running). every > 1: one model per lake, updated every step but
    asked only at steps t % every == 0 and at the lake's 33/66/100 % steps; its estimate is held
    in between and each fresh prediction of a lake is timed on its own.
    """
    b, t_max = len(rec.seeds), rec.steps
    running = np.arange(t_max + 1)[None, :] <= rec.lengths[:, None]
    errors = {k: np.full((b, t_max + 1), np.nan) for k in ERRORS}
    samples = np.zeros((b, t_max + 1), dtype=np.int64)
    trace = ModelTrace(errors, samples)
    hasher = hashlib.blake2b(digest_size=16)
    count = np.zeros(b, dtype=np.int64)
    if every == 1:
        model = make(b)
        model.reset(np.arange(b))
    else:
        lakes = [make(1) for _ in range(b)]
        for lake in lakes:
            lake.reset(np.arange(1))
        estimate = np.zeros((b, *rec.mask.shape), dtype=np.float32)
        due = np.zeros((b, t_max + 1), dtype=bool)
        due[:, ::every] = True
        np.put_along_axis(due, np.minimum(table_steps(rec.lengths), t_max), True, axis=1)
    for t, (rows, cols, values, valid) in enumerate(rec.updates):
        _hash_step(hasher, t, rows, cols, values, valid)
        count += valid.sum(axis=1)
        samples[:, t] = count
        live = running[:, t]
        if every == 1:
            t0 = time.perf_counter()
            model.update(rows, cols, values, valid)
            estimate = model.predict()
            dt = time.perf_counter() - t0
            trace.wall_s += dt
            if live.any():
                trace.timings.append((t, float(count[live].mean()), int(live.sum()), 1000 * dt / live.sum()))
        else:
            for i, lake in enumerate(lakes):
                t0 = time.perf_counter()
                lake.update(rows[i : i + 1], cols[i : i + 1], values[i : i + 1], valid[i : i + 1])
                fresh = due[i, t] and live[i]
                if fresh:
                    estimate[i] = lake.predict()[0]
                dt = time.perf_counter() - t0
                trace.wall_s += dt
                if fresh:
                    trace.timings.append((t, float(count[i]), 1, 1000 * dt))
        for k, v in map_errors(estimate, rec.truth_at(t), rec.mask, floor=floor).items():
            errors[k][live, t] = v[live]
    trace.digest = hasher.hexdigest()
    return trace


def _hash_step(hasher, t: int, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
    """Add the valid samples of every lake at step t to the digest."""
    for i in range(len(rows)):
        ok = valid[i]
        hasher.update(np.array([t, i], dtype=np.int64).tobytes())
        hasher.update(rows[i, ok].astype(np.int64).tobytes())
        hasher.update(cols[i, ok].astype(np.int64).tobytes())
        hasher.update(values[i, ok].astype(np.float32).tobytes())


@dataclass(frozen=True)
class Comparison:
    """Every model's traces over all episodes, merged across batches (E episodes, T_max + 1 steps)."""

    models: list[str]
    """Models that ran, in order."""
    seeds: np.ndarray
    """(E,) uint64 episode seeds."""
    lengths: np.ndarray
    """(E,) fleet steps of each mission."""
    errors: dict[str, dict[str, np.ndarray]]
    """Model -> metric -> (E, T_max + 1), NaN after each mission's end."""
    samples: dict[str, np.ndarray]
    """Model -> (E, T_max + 1) samples given to the model by the end of each step."""
    timings: dict[str, np.ndarray]
    """Model -> (R, 5) rows (batch, step, samples M, lakes, ms per lake) of its fresh predictions."""
    digests: dict[str, str]
    """Model -> digest of the whole sample stream it was given."""
    wall_s: dict[str, float]
    """Model -> seconds in its update and predict calls; "fleet" -> seconds recording the missions."""
    settings: dict
    """What was run: benchmark, map, fleet, seeds, mission cap, model cadence, metric definitions."""

    def at(self, model: str, metric: str, fractions=FRACTIONS) -> np.ndarray:
        """(E, F) per-episode values at each fraction of the mission."""
        steps = table_steps(self.lengths, fractions)
        return np.take_along_axis(self.errors[model][metric], steps, axis=1)


def merge(models: list[str], recordings: list[Recording], traces: dict[str, list[ModelTrace]], *, fleet_s: float,
          settings: dict) -> Comparison:
    """Concatenate per-batch traces along the episodes, padding the step axis with NaN (samples: with the last count)."""
    width = max(r.steps for r in recordings) + 1

    def pad(a: np.ndarray, edge: bool = False) -> np.ndarray:
        extra = ((0, 0), (0, width - a.shape[1]))
        return np.pad(a, extra, mode="edge") if edge else np.pad(a, extra, constant_values=np.nan)

    def rows(i: int, trace: ModelTrace) -> np.ndarray:
        return np.array([(i, *row) for row in trace.timings], dtype=np.float64).reshape(-1, 5)

    digests = {}
    for m in models:
        hasher = hashlib.blake2b(digest_size=16)
        for trace in traces[m]:
            hasher.update(trace.digest.encode())
        digests[m] = hasher.hexdigest()
    return Comparison(
        models=list(models),
        seeds=np.concatenate([r.seeds for r in recordings]),
        lengths=np.concatenate([r.lengths for r in recordings]),
        errors={m: {k: np.concatenate([pad(t.errors[k]) for t in traces[m]]) for k in ERRORS} for m in models},
        samples={m: np.concatenate([pad(t.samples, edge=True) for t in traces[m]]) for m in models},
        timings={m: np.concatenate([rows(i, t) for i, t in enumerate(traces[m])]) for m in models},
        digests=digests,
        wall_s={"fleet": fleet_s, **{m: sum(t.wall_s for t in traces[m]) for m in models}},
        settings=settings,
    )
