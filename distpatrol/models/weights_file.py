"""Reading a weights file a user named: there, matching its folder's manifest where sealed, and safetensors."""

from __future__ import annotations

from pathlib import Path

from safetensors import SafetensorError, safe_open

from distpatrol.errors import InputError, MissingFileError
from distpatrol.sealed import verify_folder


def read_weights(path: Path, what: str) -> tuple[dict, dict]:
    """(tensors, metadata) of a safetensors file; `what` names it in the errors ("policy weights", ...).

    Raises MissingFileError for no file, and InputError for a file its sealed folder's manifest no
    longer matches (truncated or altered) or one that is not safetensors.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"no {what} at {path}")
    verify_folder(path.parent)
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: f.get_tensor(k) for k in f.keys()}, dict(f.metadata() or {})
    except SafetensorError as exc:
        raise InputError(f"{path}: not a safetensors file ({exc})") from exc
