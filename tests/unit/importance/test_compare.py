"""The model comparison: paired sample streams, exact error metrics, the 33/66/100 % rows and every output file."""

from __future__ import annotations

import csv
import io
import json
from collections import defaultdict

import numpy as np
import pytest

from distpatrol.config.load import with_overrides
from distpatrol.config.schema import ExperimentConfig
from distpatrol.importance.compare import FRACTIONS, build_fleet, record_missions, replay, table_steps
from distpatrol.importance.compare_report import ERROR_COLUMNS, TABLE_COLUMNS, TIME_COLUMNS, WILCOXON_COLUMNS
from distpatrol.importance.compare_run import benchmark_config, compare_models

MAP = "random:5:24x32"
PNG = b"\x89PNG\r\n\x1a\n"
FILES = ("errors.csv", "tables.csv", "tables.md", "wilcoxon.csv", "update_times.csv", "errors.png", "update_times.png",
         "summary.json", "config.yaml")
STEPS, GP_EVERY = 12, 50


def read_csv(path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames), list(reader)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """Two 12-step missions on a small lake; vae_unet asked for without weights."""
    out = tmp_path_factory.mktemp("models")
    log = io.StringIO()
    cfg = benchmark_config(ExperimentConfig(), "algae_bloom", MAP)
    summary = compare_models(
        cfg, out, models=["myopic", "rknn", "gp", "vae_unet"], episodes=2, batch=2, steps=STEPS, gp_every=GP_EVERY, log=log,
    )
    return out, summary, log.getvalue()


@pytest.fixture(scope="module")
def dynamic_recording():
    """Two 10-step dynamic algae-bloom missions (the truth moves every step)."""
    cfg = benchmark_config(with_overrides(ExperimentConfig(), ["env.n_agents=3"]), "algae_bloom_dynamic", MAP)
    env, planner = build_fleet(cfg, 2, seed=0)
    return record_missions(env, planner, np.array([11, 12], dtype=np.uint64), max_steps=10)


class Oracle:
    """Predicts the recorded ground truth of the step just fed."""

    name = "oracle"

    def __init__(self, rec):
        self.rec, self.t = rec, -1

    def reset(self, index):
        self.t = -1

    def update(self, rows, cols, values, valid):
        self.t += 1

    def predict(self):
        out = np.zeros((len(self.rec.seeds), *self.rec.mask.shape), dtype=np.float32)
        out[:, self.rec.mask] = self.rec.truth_at(self.t)
        return out


class Zero:
    """Predicts 0 everywhere."""

    name = "zero"

    def __init__(self, batch, shape):
        self.out = np.zeros((batch, *shape), dtype=np.float32)

    def reset(self, index):
        pass

    def update(self, rows, cols, values, valid):
        pass

    def predict(self):
        return self.out


def test_writes_every_file(compared):
    out, summary, _ = compared
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    for name in ("errors.png", "update_times.png"):
        assert (out / name).read_bytes()[:8] == PNG
    for name, columns in (("errors.csv", ERROR_COLUMNS), ("tables.csv", TABLE_COLUMNS), ("wilcoxon.csv", WILCOXON_COLUMNS),
                          ("update_times.csv", TIME_COLUMNS)):
        assert read_csv(out / name)[0] == list(columns)
    strict = json.loads((out / "summary.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-finite {c}"))
    assert strict["models"] == ["myopic", "rknn", "gp"] == summary["models"]
    assert "## RMSE" in (out / "tables.md").read_text() and "## weighted RMSE" in (out / "tables.md").read_text()


def test_vae_without_weights_is_skipped_with_a_message(compared):
    _, summary, log = compared
    assert "--vae" in summary["skipped"]["vae_unet"]
    assert "skipping vae_unet" in log
    assert "myopic   batch 1/1 (2/2 episodes)" in log


def test_gp_cadence_is_recorded(compared):
    out, summary, _ = compared
    assert summary["gp_every"] == GP_EVERY and "every 50 steps" in summary["gp_cadence"]
    refits = {int(r["step"]) for r in read_csv(out / "update_times.csv")[1] if r["model"] == "gp"}
    assert refits == {0, 4, 8, 12}  # every 50 from 0, then the 33/66/100 % steps of 12-step missions
    gp = [float(r["rmse"]) for r in read_csv(out / "errors.csv")[1] if r["model"] == "gp" and r["episode"] == "0"]
    assert gp[1:4] == [gp[0]] * 3 and gp[5:8] == [gp[4]] * 3  # held between refits


def test_every_model_saw_the_same_samples(compared):
    out, summary, _ = compared
    stream = summary["sample_stream"]
    assert stream["identical"] and len(set(stream["digests"].values())) == 1
    assert len(set(stream["samples"].values())) == 1 and stream["samples"]["gp"] > 0
    per_model = defaultdict(list)
    for r in read_csv(out / "errors.csv")[1]:
        per_model[r["model"]].append((r["episode"], r["step"], r["samples"]))
    assert per_model["myopic"] == per_model["rknn"] == per_model["gp"]
    assert len(per_model["gp"]) == 2 * (STEPS + 1)


def test_table_rows_are_the_values_at_33_66_100_percent(compared):
    out, _, _ = compared
    rmse = defaultdict(dict)
    for r in read_csv(out / "errors.csv")[1]:
        rmse[(r["model"], int(r["episode"]))][int(r["step"])] = float(r["rmse"])
    rows = {(r["model"], r["metric"]): r for r in read_csv(out / "tables.csv")[1]}
    for model in ("myopic", "rknn", "gp"):
        for key, step in (("p33", 4), ("p66", 8), ("p100", 12)):
            expected = np.mean([rmse[(model, e)][step] for e in (0, 1)])
            assert float(rows[(model, "rmse")][f"{key}_mean"]) == pytest.approx(expected, rel=1e-12)


def test_table_steps_round_each_mission():
    steps = table_steps(np.array([100, 30, 200, 1]), FRACTIONS)
    assert steps.tolist() == [[33, 66, 100], [10, 20, 30], [66, 132, 200], [1, 1, 1]]


def test_wilcoxon_tests_the_best_model_against_each_other(compared):
    _, summary, _ = compared
    rmse = [r for r in summary["wilcoxon"] if r["metric"] == "rmse" and r["percent"] == 100]
    assert len(rmse) == 2 and len({r["best"] for r in rmse}) == 1
    assert {r["other"] for r in rmse} | {rmse[0]["best"]} == {"myopic", "rknn", "gp"}
    assert all(0.0 <= r["p_value"] <= 1.0 for r in rmse)


def test_oracle_has_zero_error(dynamic_recording):
    rec = dynamic_recording
    assert len(rec.truth) == rec.steps + 1 and not np.array_equal(rec.truth[0], rec.truth[-1])
    trace = replay(lambda b: Oracle(rec), rec)
    assert np.nanmax(trace.errors["rmse"]) == 0.0 and np.nanmax(trace.errors["weighted_rmse"]) == 0.0
    assert np.nanmin(trace.errors["r2"]) == 1.0


@pytest.mark.parametrize("every", [1, 3])
def test_zero_estimator_error_is_the_rms_of_the_truth(dynamic_recording, every):
    rec = dynamic_recording
    trace = replay(lambda b: Zero(b, rec.mask.shape), rec, every=every)
    rms = np.sqrt(np.mean(rec.truth.astype(np.float64) ** 2, axis=2)).T  # (B, T + 1)
    np.testing.assert_allclose(trace.errors["rmse"], rms, rtol=1e-12)
    weights = np.clip(rec.truth.astype(np.float64), 0.1, 1.0)
    wrms = np.sqrt((weights * rec.truth**2).sum(axis=2) / weights.sum(axis=2)).T
    np.testing.assert_allclose(trace.errors["weighted_rmse"], wrms, rtol=1e-6)


def test_unknown_model_is_refused(tmp_path):
    with pytest.raises(ValueError, match="distinct names"):
        compare_models(benchmark_config(ExperimentConfig(), None, MAP), tmp_path, models=["myopic", "poly"], episodes=1)


def test_missions_longer_than_the_vae_was_trained_on_are_warned_of(tmp_path):
    import torch

    from distpatrol.maps import load_lake
    from distpatrol.models.vae_checkpoint import save_vae
    from distpatrol.models.vae_unet import VAEUNet

    torch.manual_seed(0)
    info = {"map_shape": list(load_lake(MAP).mask.shape), "mission_steps": 5}
    weights = save_vae(VAEUNet(width=2), tmp_path / "vae.safetensors", info=info)
    log = io.StringIO()
    summary = compare_models(benchmark_config(ExperimentConfig(), "algae_bloom", MAP), tmp_path / "out",
                             models=["myopic", "vae_unet"], episodes=1, steps=8, vae=weights, log=log)
    assert summary["warnings"] == [
        "vae_unet was trained on missions of 5 steps, these run to 8: past step 5 it meets inputs it never saw "
        "(--steps 5 keeps to its range)"
    ]
    assert "[models] warning: vae_unet was trained on missions of 5 steps" in log.getvalue()
    text = (tmp_path / "out" / "tables.md").read_text()
    assert "**warning**: vae_unet was trained" in text
    assert summary["vae_samples"] == 16 and f"- VAE-UNet: {weights}, its estimate the mean of 16 prior draw(s), the measured value at measured cells" in text


def test_no_warning_within_the_vae_range(compared):
    assert compared[1]["warnings"] == [] and "warning" not in compared[2]
