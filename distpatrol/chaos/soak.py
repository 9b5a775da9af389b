"""A long run of the main job: every role's memory, threads, open files and metric series, polled as it goes."""

from __future__ import annotations

import json
import os
import sys
import time
import urllib.request
from pathlib import Path
from typing import TextIO

from distpatrol.config.schema import ExperimentConfig
from distpatrol.launch.distributed import train_distributed
from distpatrol.metrics.exporter import TARGETS_FILE

#: RSS may grow by at most this fraction once the replay buffer is full.
RSS_GROWTH_LIMIT = 0.05
#: Metric series one process may export.
SERIES_LIMIT = 5000


def process_facts(pid: int) -> dict:
    """RSS in bytes, threads and open file descriptors of a process, from /proc."""
    fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return {
        "rss": int(fields["VmRSS"].split()[0]) * 1024,
        "threads": int(fields["Threads"]),
        "fds": len(os.listdir(f"/proc/{pid}/fd")),
    }


def series_count(target: str) -> int:
    """Samples one scrape of http://target/metrics returns."""
    with urllib.request.urlopen(f"http://{target}/metrics", timeout=5) as reply:
        return sum(1 for line in reply.read().decode().splitlines() if line and not line.startswith("#"))


class _Soak:
    """The status hook: a row per role every `every_s` seconds, and when the replay buffer filled (its ring wrapped)."""

    def __init__(self, out: Path, every_s: float):
        self.out, self.every_s = out, every_s
        self.rows: list[dict] = []
        self.full_s: float | None = None
        self.next_s = 0.0

    def __call__(self, stats: dict, elapsed: float) -> None:
        replay = stats["replay"]
        if self.full_s is None and replay["inserted"] >= replay["capacity"]:  # the ring has wrapped: steady state
            self.full_s = elapsed
        if elapsed < self.next_s:
            return
        self.next_s = elapsed + self.every_s
        pids = {"driver": os.getpid(), "replay": replay["pid"], "learner": stats["learner"]["pid"]}
        pids |= {f"worker{i}": w["pid"] for i, w in enumerate(stats["workers"])}
        targets = json.loads((self.out / TARGETS_FILE).read_text()) if (self.out / TARGETS_FILE).is_file() else []
        series = {}
        for target in targets:
            labels = target["labels"]
            name = labels["role"] if labels["role"] != "worker" else f"worker{labels['id']}"
            series[name] = series_count(target["targets"][0])
        row = {"t": round(elapsed, 1), "replay_size": replay["size"], "full": self.full_s is not None}
        row |= {name: {**process_facts(pid), "series": series.get(name)} for name, pid in pids.items()}
        self.rows.append(row)


def chaos_soak(cfg: ExperimentConfig, out: Path, *, minutes: float = 30.0, every_s: float = 30.0, log: TextIO = sys.stderr) -> dict:
    """Run `cfg` for `minutes` and judge each process: RSS flat within 5 % once the buffer is full, threads and open
    files constant (and, looser, not growing), metric series under 5,000. Writes soak.json (every row) into `out`."""
    watch = _Soak(out, every_s)
    began = time.monotonic()
    train_distributed(cfg, out, log=log, seconds=minutes * 60.0, on_status=watch)
    after = [r for r in watch.rows if r["full"]]
    roles = [k for k in watch.rows[0] if isinstance(watch.rows[0][k], dict)] if watch.rows else []
    verdict = {}
    for role in roles:
        if len(after) < 2:
            break
        rss = [r[role]["rss"] for r in after]
        threads, fds = ([r[role][kind] for r in after] for kind in ("threads", "fds"))
        series = [r[role]["series"] for r in watch.rows if r[role]["series"] is not None]
        verdict[role] = {
            "rss_mib_when_full": round(rss[0] / 2**20, 1), "rss_mib_at_end": round(rss[-1] / 2**20, 1),
            "rss_growth": round(max(rss) / rss[0] - 1.0, 4), "threads": sorted(set(threads)), "fds": sorted(set(fds)),
            "threads_growth": _growth(threads), "fds_growth": _growth(fds), "max_series": max(series, default=None),
        }
    (out / "soak.json").write_text(json.dumps({"rows": watch.rows, "roles": verdict}, indent=1))
    flat = bool(verdict) and all(v["rss_growth"] <= RSS_GROWTH_LIMIT for v in verdict.values())
    steady = bool(verdict) and all(len(v["threads"]) == 1 and len(v["fds"]) == 1 for v in verdict.values())
    no_growth = bool(verdict) and all(v["threads_growth"] <= 0 and v["fds_growth"] <= 0 for v in verdict.values())
    bounded = bool(verdict) and all(v["max_series"] is None or v["max_series"] < SERIES_LIMIT for v in verdict.values())
    return {
        "bench": "chaos_soak", "minutes": minutes, "wall_s": round(time.monotonic() - began, 1),
        "replay_full_at_s": round(watch.full_s, 1) if watch.full_s is not None else None, "polls_after_full": len(after),
        "rss_flat": flat, "threads_and_fds_constant": steady, "threads_and_fds_not_growing": no_growth,
        "series_bounded": bounded, "roles": verdict,
    }


def _growth(counts: list[int]) -> int:
    """How far the last third of the polls' counts rose above the first third's highest (<= 0: no growth).

    A thread or file that comes and goes (a snapshot's writer, a scrape) makes a count differ by one
    from poll to poll; a leak makes the later highs rise.
    """
    third = max(len(counts) // 3, 1)
    return max(counts[-third:]) - max(counts[:third])
