"""Files written whole or not at all (temporary file + rename), their SHA-256, and .npy arrays without pickle."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np


def write_atomic(path: Path, data: bytes) -> Path:
    """Write `data` to `path` through a temporary sibling and a rename, so readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def write_json(path: Path, obj) -> Path:
    """`obj` as indented JSON, atomically."""
    return write_atomic(path, (json.dumps(obj, indent=2) + "\n").encode())


def save_array(path: Path, array: np.ndarray) -> str:
    """Save `array` as .npy atomically; returns the file's SHA-256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, np.ascontiguousarray(array), allow_pickle=False)
    digest = sha256(tmp)
    tmp.replace(path)
    return digest


def load_array(path: Path, digest: str | None = None) -> np.ndarray:
    """Load a .npy file without pickle; ValueError when `digest` is given and the file's SHA-256 differs."""
    if digest is not None and sha256(path) != digest:
        raise ValueError(f"{path}: SHA-256 differs from the manifest's (the file changed or is damaged)")
    return np.load(path, allow_pickle=False)


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
