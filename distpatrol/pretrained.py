"""Trained models shipped in the package, named `pretrained:NAME`: sealed folders verified on every load."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from distpatrol.errors import InputError
from distpatrol.sealed import SealError, verify_sealed, write_sealed

PREFIX = "pretrained:"
#: One sealed folder per model: its weights file, INFO_FILE, and the manifest of their sha256s.
ROOT = Path(__file__).resolve().parent / "weights"
#: What a model is (kind: policy or vae; its file), how it was made (config, command, commit) and what it reached.
INFO_FILE = "info.json"
KINDS = ("policy", "vae")


class PretrainedError(InputError):
    """An unknown, damaged or mismatched pretrained model; the message names it."""


def is_pretrained(spec) -> bool:
    """Whether `spec` (a string, or a path as a command's Path option parses it) names a shipped model."""
    return isinstance(spec, str | Path) and str(spec).startswith(PREFIX)


def shipped(kind: str | None = None) -> list[str]:
    """Names of the shipped models (of one kind when given), sorted."""
    names = sorted(p.name for p in ROOT.glob("*/") if p.is_dir() and not p.name.startswith("."))
    return [n for n in names if kind is None or _read_info(ROOT / n).get("kind") == kind]


def pretrained_info(spec: str, kind: str) -> dict:
    """The verified info of the model `spec` names (PretrainedError when unknown, damaged or of another kind)."""
    name = str(spec)[len(PREFIX):]
    folder = ROOT / name
    if not name or "/" in name or not folder.is_dir():
        raise PretrainedError(f"{spec}: no such pretrained model; shipped: {', '.join(shipped(kind)) or 'none'}")
    try:
        verify_sealed(folder, required=[INFO_FILE])
    except SealError as exc:
        raise PretrainedError(f"{spec}: damaged: {exc}") from exc
    info = _read_info(folder)
    if info.get("kind") != kind:
        raise PretrainedError(f"{spec} is a {info.get('kind')} model, not a {kind}; shipped {kind} models: {', '.join(shipped(kind))}")
    return info


def resolve_weights(spec, kind: str) -> Path:
    """The weights file a spec names: a shipped model's, verified, or the path itself."""
    if not is_pretrained(spec):
        return Path(spec)
    info = pretrained_info(spec, kind)
    return ROOT / str(spec)[len(PREFIX):] / info["file"]


def ship(name: str, weights: Path, info: dict) -> Path:
    """Seal `weights` and `info` (kind, and how it was made) as the shipped model `name`; returns its folder."""
    if info.get("kind") not in KINDS:
        raise ValueError(f"info['kind'] must be one of {KINDS}, got {info.get('kind')!r}")
    weights = Path(weights)

    def fill(tmp: Path) -> None:
        shutil.copyfile(weights, tmp / weights.name)
        (tmp / INFO_FILE).write_text(json.dumps({**info, "file": weights.name}, indent=1) + "\n")

    return write_sealed(ROOT / name, fill)


def _read_info(folder: Path) -> dict:
    try:
        return json.loads((folder / INFO_FILE).read_text())
    except (OSError, ValueError):
        return {}
