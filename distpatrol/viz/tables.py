"""CSV tables of results: dict rows under a fixed header."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path


def write_rows(path: Path, columns: Sequence[str], rows: list[dict]) -> Path:
    """A CSV of dict rows with the given header; returns its path."""
    with Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)
