"""Fixtures of the integration tests."""

from __future__ import annotations

from pathlib import Path

import pytest


def _ray_processes() -> set[int]:
    """PIDs of Ray's own processes (gcs_server, raylet, ray:: workers) on this machine."""
    found = set()
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ")
            except OSError:
                continue
            if b"gcs_server" in cmd or b"raylet" in cmd or cmd.startswith(b"ray::"):
                found.add(int(proc.name))
    return found


@pytest.fixture(scope="session")
def ray_processes():
    """A function listing the PIDs of Ray's processes, to check that none outlives a shutdown."""
    return _ray_processes
