"""A training run's live log: CSV files and TensorBoard events under <run>/log, flushed as it goes, continued on resume."""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

#: The columns of each CSV file; a row's other keys are not written.
COLUMNS = {
    "episodes": ("episode", "updates", "worker", "lake", "seed", "epsilon", "return", "score", "mean_idleness", "coverage", "r2", "steps"),
    "evaluations": ("episode", "updates", "score", "r2", "coverage", "mean_idleness"),
    "updates": ("updates", "episode", "loss"),
    "progress": ("episode", "seconds", "env_steps_per_s", "updates_per_s", "updates", "epsilon", "loss", "replay_size", "vae_loss"),
}
#: Columns read back as integers.
INTEGERS = {"episode", "updates", "worker", "lake", "seed", "steps"}
#: TensorBoard tags of each file's figures, drawn against the episode count.
TAGS = {
    "episodes": {"return": "episode/return", "score": "episode/score", "epsilon": "episode/epsilon"},
    "evaluations": {"score": "eval/score", "r2": "eval/r2", "coverage": "eval/coverage", "mean_idleness": "eval/mean_idleness"},
    "updates": {"loss": "train/loss"},
    "progress": {
        "env_steps_per_s": "rate/env_steps_per_s", "updates_per_s": "rate/updates_per_s", "epsilon": "train/epsilon",
        "replay_size": "replay/size", "vae_loss": "vae/loss",
    },
}
LOG_FOLDER = "log"
TENSORBOARD = "tensorboard"


class RunLog:
    """Appends rows to <run>/log/{episodes,evaluations,updates,progress}.csv and the same figures to TensorBoard.

    Everything written is flushed with each progress row, which the training loops write when
    `progress_due` (every `flush_every_s` seconds), and on close, so a killed run keeps its log up
    to the last flush. Resuming from a checkpoint
    taken after `resume_episodes` episodes cuts the files there and goes on appending to them.
    """

    def __init__(self, run: Path, *, resume_episodes: int | None = None, flush_every_s: float = 5.0):
        from torch.utils.tensorboard import SummaryWriter  # tensorboard, only for a run that logs

        self.folder = Path(run) / LOG_FOLDER
        self.folder.mkdir(parents=True, exist_ok=True)
        self.kept = {name: self._cut(name, resume_episodes) for name in COLUMNS}
        self._files = {name: (self.folder / f"{name}.csv").open("a", newline="") for name in COLUMNS}
        self._writers = {name: csv.DictWriter(f, COLUMNS[name], extrasaction="ignore") for name, f in self._files.items()}
        for name, f in self._files.items():
            if f.tell() == 0:
                self._writers[name].writeheader()
        purge = None if resume_episodes is None else resume_episodes + 1
        self.board = SummaryWriter(str(self.folder / TENSORBOARD), purge_step=purge, flush_secs=int(flush_every_s) or 1)
        self.flush_every_s = flush_every_s
        self._last_progress = -math.inf  # the first progress row is due at once

    def write(self, name: str, row: dict) -> None:
        """One row of file `name` (a key of COLUMNS) and its figures on TensorBoard."""
        self._writers[name].writerow(row)
        step = int(row.get("episode", 0))
        for key, tag in TAGS[name].items():
            value = row.get(key)
            if isinstance(value, (int, float)) and math.isfinite(value):
                self.board.add_scalar(tag, value, step)

    def progress_due(self) -> bool:
        """Whether flush_every_s has passed since the last progress row."""
        return time.monotonic() - self._last_progress >= self.flush_every_s

    def progress(self, row: dict) -> None:
        """A progress row, and everything written so far flushed."""
        self.write("progress", row)
        self.flush()
        self._last_progress = time.monotonic()

    def flush(self) -> None:
        """Push every file to the operating system and TensorBoard's events to disk."""
        for f in self._files.values():
            f.flush()
        self.board.flush()

    def close(self) -> None:
        """Flush and close every file."""
        self.flush()
        for f in self._files.values():
            f.close()
        self.board.close()

    def _cut(self, name: str, episodes: int | None) -> list[dict]:
        """The rows of file `name` a resumed run keeps (episode <= `episodes`), the file rewritten to hold only them."""
        path = self.folder / f"{name}.csv"
        if episodes is None or not path.is_file():
            path.unlink(missing_ok=True)
            return []
        with path.open(newline="") as f:
            rows = [_typed(row) for row in csv.DictReader(f)]
        rows = [row for row in rows if row.get("episode", math.inf) <= episodes]
        partial = path.with_suffix(".csv.partial")
        with partial.open("w", newline="") as f:
            writer = csv.DictWriter(f, COLUMNS[name], extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        partial.replace(path)
        return rows


def _typed(row: dict) -> dict:
    """A CSV row with numbers for its values (NaN for empty cells; a row cut short by a kill ends early)."""
    out = {}
    for key, text in row.items():
        if key is None or text is None or text == "":  # a key the row did not have, or a line cut short
            continue
        for kind in (int, float) if key in INTEGERS else (float,):
            try:
                out[key] = kind(text)
                break
            except ValueError:  # the last line of a killed run's file cut mid-number
                out[key] = math.nan
    return out
