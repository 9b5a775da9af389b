"""Zenoh TCP endpoints: validation and free loopback ports (no zenoh import, so launchers can use it)."""

from __future__ import annotations

import re
import socket

_ENDPOINT = re.compile(r"tcp/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")


def check_endpoint(endpoint: str) -> str:
    """Return `endpoint` if it is a plain `tcp/<host>:<port>` locator, else raise ValueError naming it.

    Other protocols, metadata (`?...`) and interface suffixes (`#...`) are refused.
    """
    match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None or int(match["port"]) > 65535:
        raise ValueError(f"endpoint {endpoint!r}: expected tcp/<host>:<port>, e.g. tcp/127.0.0.1:7447")
    return endpoint


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A `tcp/<host>:<port>` endpoint on a port that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"
