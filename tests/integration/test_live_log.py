"""A training run's live log survives SIGKILL up to its last flush, a resumed run continues the same files, and
backend local serves every role's Prometheus metrics meanwhile."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from distpatrol.metrics.exporter import TARGETS_FILE

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow, pytest.mark.long]  # over a minute: with the other long runs, after the default tests


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _scalars(folder: Path, tag: str) -> list:
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    return events.Scalars(tag) if tag in events.Tags()["scalars"] else []


def _train(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "distpatrol.cli", "train", "--config", "configs/smoke.yaml", "-o", str(out), *extra,
           "backend=local", "train.eval_every=20", "train.checkpoint_every=20"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def test_sigkill_keeps_the_log_and_resume_continues_it(tmp_path):
    out = tmp_path / "run"
    proc = _train(out, "train.episodes=1000000")
    log = out / "log"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:  # past a checkpoint and a few flushes
            if (out / "checkpoints" / "episode_000040").is_dir() and len(_rows(log / "progress.csv")) >= 3:
                break
            time.sleep(0.5)
        assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
        targets = {t["labels"]["role"]: t["targets"][0] for t in json.loads((out / TARGETS_FILE).read_text())}
        assert set(targets) == {"replay", "learner", "worker", "driver"}  # each role's metrics, as backend ray serves them
        scraped = urllib.request.urlopen(f"http://{targets['learner']}/metrics", timeout=10).read().decode()
        assert 'distpatrol_learner_updates_total{id="0",role="learner"}' in scraped
        driver = urllib.request.urlopen(f"http://{targets['driver']}/metrics", timeout=10).read().decode()
        assert 'distpatrol_episodes_total{id="0",role="driver"}' in driver
        time.sleep(6)  # one more flush (every 5 s) after the checkpoint's episodes
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (out / "train_log.json").exists()  # killed: nothing was written at the end
    episodes = _rows(log / "episodes.csv")
    assert len(episodes) >= 40 and [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))
    assert all(r["score"] not in ("", "nan") for r in episodes)
    assert len(_rows(log / "evaluations.csv")) >= 2
    scores = _scalars(log / "tensorboard", "episode/score")  # its own writer flushes too: it may be a little ahead
    assert [s.step for s in scores] == list(range(1, len(scores) + 1)) and len(scores) >= 40
    assert _scalars(log / "tensorboard", "rate/env_steps_per_s")

    checkpoints = sorted((out / "checkpoints").glob("episode_*"))
    kept = int(checkpoints[-1].name.split("_")[1])
    resumed = _train(out, "--resume", str(out), f"train.episodes={kept + 10}")  # continues the same files
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err.decode()[-3000:]
    episodes = _rows(log / "episodes.csv")
    assert [int(r["episode"]) for r in episodes] == list(range(1, kept + 11))
    assert all(r["score"] not in ("", "nan") for r in episodes)  # no NaN rows for the episodes before the resume
    steps = [s.step for s in _scalars(log / "tensorboard", "episode/score")]
    assert max(steps) == kept + 10
