"""`distpatrol train` on backend ray stops cleanly on SIGTERM: a last checkpoint, no Ray process or port left."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.ray, pytest.mark.zenoh, pytest.mark.slow]


def test_sigterm_checkpoints_and_leaves_nothing_behind(tmp_path, ray_processes):
    before = ray_processes()
    out = tmp_path / "run"
    cmd = [
        sys.executable, "-m", "distpatrol.cli", "train", "--config", "configs/smoke.yaml", "backend=ray",
        "train.workers=2", "train.episodes=1000000", "train.eval_every=1000000", "-o", str(out),
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 240
        while not (out / "prometheus_targets.json").is_file() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        assert (out / "prometheus_targets.json").is_file(), proc.stderr.read().decode()[-3000:] if proc.poll() is not None else "no start"
        time.sleep(5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err.decode()[-3000:]
    assert "SIGTERM" in err.decode()
    assert (out / "checkpoints" / "final" / "state.json").is_file()
    for name in ("episodes", "progress"):  # the live log, on backend ray too
        assert len((out / "log" / f"{name}.csv").read_text().splitlines()) > 1, name
    assert list((out / "log" / "tensorboard").glob("events.out.tfevents.*"))
    for target in json.loads((out / "prometheus_targets.json").read_text()):
        host, port = target["targets"][0].split(":")
        with pytest.raises(ConnectionRefusedError):
            socket.create_connection((host, int(port)), timeout=2)
    deadline = time.monotonic() + 15
    while ray_processes() - before and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not ray_processes() - before
