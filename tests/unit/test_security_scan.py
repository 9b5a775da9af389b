"""The package never deserialises with pickle: no pickle/marshal/shelve, no yaml.load, torch.load only weights-only."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import distpatrol

PACKAGE = Path(distpatrol.__file__).parent
#: Modules that can run pickled bytes, or code, when they read data.
UNSAFE_MODULES = {"pickle", "cPickle", "dill", "cloudpickle", "marshal", "shelve", "joblib"}


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            yield node


def _name(func: ast.expr) -> str:
    """Dotted name of a called function (`torch.load`, `np.load`, `yaml.load`), '' when not a plain name."""
    parts = []
    while isinstance(func, ast.Attribute):
        parts.append(func.attr)
        func = func.value
    if isinstance(func, ast.Name):
        parts.append(func.id)
        return ".".join(reversed(parts))
    return ""


def _keyword(call: ast.Call, name: str):
    for keyword in call.keywords:
        if keyword.arg == name:
            return keyword.value
    return None


def _faults(source: str, where: str) -> list[str]:
    tree = ast.parse(source)
    faults = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            faults += [f"{where}:{node.lineno}: imports {n}" for n in names if n.split(".")[0] in UNSAFE_MODULES]
    for call in _calls(tree):
        name = _name(call.func)
        line = f"{where}:{call.lineno}"
        if name in ("yaml.load", "yaml.unsafe_load", "yaml.full_load") or name.endswith(".unsafe_load"):
            faults.append(f"{line}: {name} (use yaml.safe_load)")
        if name == "torch.load":
            value = _keyword(call, "weights_only")
            if not (isinstance(value, ast.Constant) and value.value is True):
                faults.append(f"{line}: torch.load without weights_only=True")
        if name in ("np.load", "numpy.load"):
            value = _keyword(call, "allow_pickle")
            if not (isinstance(value, ast.Constant) and value.value is False):
                faults.append(f"{line}: np.load without allow_pickle=False")
        if name in ("eval", "exec"):
            faults.append(f"{line}: {name}()")
    return faults


def test_the_package_has_no_unsafe_deserialisation():
    faults = []
    for path in sorted(PACKAGE.rglob("*.py")):
        faults += _faults(path.read_text(), str(path.relative_to(PACKAGE.parent)))
    assert not faults, "\n".join(faults)


@pytest.mark.parametrize("source, fault", [
    ("import pickle", "imports pickle"),
    ("from cloudpickle import loads", "imports cloudpickle"),
    ("import yaml\nyaml.load(s)", "yaml.load"),
    ("import torch\ntorch.load(p)", "torch.load without weights_only=True"),
    ("import torch\ntorch.load(p, weights_only=False)", "torch.load without weights_only=True"),
    ("import numpy as np\nnp.load(p)", "np.load without allow_pickle=False"),
    ("eval(text)", "eval()"),
])
def test_the_scan_finds_each_unsafe_pattern(source, fault):
    assert any(fault in f for f in _faults(source, "x.py"))


def test_the_scan_accepts_the_safe_forms():
    safe = "import yaml, torch, numpy as np\nyaml.safe_load(s)\ntorch.load(p, weights_only=True)\nnp.load(p, allow_pickle=False)"
    assert _faults(safe, "x.py") == []
