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


def _listening() -> set[tuple[str, int]]:
    """(address, port) of every listening TCP socket on this machine, from /proc/net/tcp and tcp6."""
    found = set()
    for table, width in (("tcp", 8), ("tcp6", 32)):
        try:
            lines = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            if state == "0A":  # LISTEN
                address, port = local.split(":")
                found.add((address[:width], int(port, 16)))
    return found


#: Loopback as /proc/net writes it: 127.0.0.1, ::1 and ::ffff:127.0.0.1.
LOOPBACK = {"0100007F", "00000000000000000000000001000000", "0000000000000000FFFF00000100007F"}


@pytest.fixture(scope="session")
def non_loopback_listeners():
    """A function returning the listening sockets not bound to loopback."""
    return lambda: {(a, p) for a, p in _listening() if a not in LOOPBACK}
