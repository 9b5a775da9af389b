"""Sealed folders: written in a hidden sibling, every file fsynced, a manifest of sha256s last, then renamed into place.

A process killed at any moment leaves either the previous folder or the new one, never a mix;
`verify_sealed` tells a complete folder from one cut short or altered.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

from distpatrol.errors import InputError

MANIFEST_FILE = "manifest.json"
#: Prefix of the folders a sealed folder is written in before it is renamed into place.
PARTIAL = ".partial-"


class SealError(InputError):
    """A sealed folder that is incomplete or altered; the message names the folder and the file."""


def write_sealed(folder: Path, fill: Callable[[Path], None]) -> Path:
    """Have `fill(tmp)` write the files, seal them and move them to `folder` (replacing one there); returns it.

    One writer per folder: stale partial folders of a writer killed mid-way are removed first.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    for stale in folder.parent.glob(f"{PARTIAL}{folder.name}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    partial = folder.with_name(f"{PARTIAL}{folder.name}-{os.getpid()}")
    partial.mkdir()
    fill(partial)
    _seal(partial)
    if folder.exists():  # a folder cannot be renamed over another: move the old one aside first
        old = folder.with_name(f"{PARTIAL}{folder.name}-{os.getpid()}-old")
        shutil.rmtree(old, ignore_errors=True)
        folder.rename(old)
        partial.rename(folder)
        shutil.rmtree(old)
    else:
        partial.rename(folder)
    fsync(folder.parent)
    return folder


def remove_sealed(folder: Path) -> None:
    """Delete a sealed folder: renamed to a hidden partial first, so a process killed mid-way leaves it whole or hidden."""
    folder = Path(folder)
    gone = folder.with_name(f"{PARTIAL}{folder.name}-{os.getpid()}-gone")
    shutil.rmtree(gone, ignore_errors=True)
    folder.rename(gone)
    fsync(folder.parent)
    shutil.rmtree(gone)


def verify_sealed(folder: Path, required: Iterable[str] = ()) -> None:
    """Raise SealError unless `folder` has a manifest listing `required`, and every listed file with its size and sha256."""
    folder = Path(folder)
    manifest = folder / MANIFEST_FILE
    if not manifest.is_file():
        raise SealError(f"{folder}: no {MANIFEST_FILE}: the folder is incomplete")
    try:
        files = json.loads(manifest.read_text())["files"]
    except (ValueError, KeyError, TypeError) as exc:
        raise SealError(f"{manifest}: unreadable manifest ({exc})") from exc
    for name in required:
        if name not in files:
            raise SealError(f"{manifest}: {name} is not listed")
    for name, entry in files.items():
        path = folder / name
        if not path.is_file():
            raise SealError(f"{folder}: {name} is missing")
        if path.stat().st_size != entry["bytes"] or _sha256(path) != entry["sha256"]:
            raise SealError(f"{path}: its size or sha256 differs from the manifest (truncated or altered)")


def verify_folder(folder: Path) -> None:
    """verify_sealed for a folder that holds a manifest (a sealed one); a folder without one is not sealed and passes."""
    if (Path(folder) / MANIFEST_FILE).is_file():
        verify_sealed(folder)


def fsync(path: Path) -> None:
    """Flush a file or a folder's entries to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _seal(folder: Path) -> None:
    """fsync every file of `folder`, then write and fsync the manifest that lists them."""
    files = {}
    for path in sorted(folder.iterdir()):
        fsync(path)
        files[path.name] = {"bytes": path.stat().st_size, "sha256": _sha256(path)}
    manifest = folder / MANIFEST_FILE
    manifest.write_text(json.dumps({"files": files}, indent=1))
    fsync(manifest)
    fsync(folder)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
