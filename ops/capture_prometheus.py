"""Picture of a live run in Prometheus: a smoke run on an embedded Ray, scraped, graphed and shot in headless Chromium.

    python ops/capture_prometheus.py -o ops/figures/prometheus_live_run.png

Needs Debian's prometheus and chromium packages. Everything listens on 127.0.0.1 and stops at the end.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The graph of the picture: env steps/s of each worker (one graph: with more, the page scrolls to the last).
EXPRESSIONS = ("sum by (role, id) (rate(distpatrol_env_steps_total[20s]))",)
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--hide-scrollbars",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path} did not appear within {timeout} s")
        time.sleep(0.5)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=ROOT / "ops" / "figures" / "prometheus_live_run.png")
    parser.add_argument("--seconds", type=float, default=90.0, help="how long the run is scraped before the picture")
    args = parser.parse_args()
    prometheus, chromium = shutil.which("prometheus"), shutil.which("chromium")
    if not (prometheus and chromium):
        print("needs prometheus and chromium (apt-get install prometheus chromium)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run_dir, ops = tmp / "run", tmp / "prometheus"
        (ops / "targets").mkdir(parents=True)
        for name in ("prometheus.yml", "alerts.yml"):
            shutil.copy(ROOT / "ops" / "prometheus" / name, ops / name)
        train = subprocess.Popen(
            [sys.executable, "-m", "distpatrol.cli", "train", "--config", "configs/smoke.yaml", "backend=ray",
             "train.episodes=100000", "train.eval_every=100000", "replay.capacity=20000", "-o", str(run_dir)],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        port = _free_port()
        server = None
        try:
            _wait_for(run_dir / "prometheus_targets.json", 180)
            (ops / "targets" / "smoke-live.json").symlink_to(run_dir / "prometheus_targets.json")
            server = subprocess.Popen(
                [prometheus, f"--config.file={ops / 'prometheus.yml'}", f"--web.listen-address=127.0.0.1:{port}",
                 f"--storage.tsdb.path={tmp / 'tsdb'}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
            time.sleep(args.seconds)
            query = {"g0.range_input": f"{max(int(args.seconds) // 60, 1)}m"}
            for i, expr in enumerate(EXPRESSIONS):
                query.update({f"g{i}.expr": expr, f"g{i}.tab": "0", f"g{i}.range_input": query["g0.range_input"]})
            url = f"http://127.0.0.1:{port}/graph?{urllib.parse.urlencode(query)}"
            urllib.request.urlopen(url, timeout=10).read()  # the server answers before the browser starts
            args.out.parent.mkdir(parents=True, exist_ok=True)
            subprocess.run(
                [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp / 'chromium'}", "--window-size=1400,800",
                 "--virtual-time-budget=20000", f"--screenshot={args.out.resolve()}", url],
                check=True, timeout=120, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
        finally:
            for process in (server, train):
                if process is not None:
                    process.terminate()
                    try:
                        process.wait(60)
                    except subprocess.TimeoutExpired:
                        process.kill()
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
