"""Zenoh endpoints (tcp/ and tls/): validation, wildcard hosts and free ports (no zenoh import, so launchers can use it)."""

from __future__ import annotations

import re
import socket
from dataclasses import dataclass
from pathlib import Path

#: The link protocols distpatrol speaks: plain TCP, and TCP wrapped in TLS.
PROTOCOLS = ("tcp", "tls")

_ENDPOINT = re.compile(r"(?P<protocol>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")

#: Hosts that listen on every interface of a machine instead of one address.
WILDCARDS = frozenset({"0.0.0.0", "::", "[::]"})


def check_endpoint(endpoint: str) -> str:
    """Return `endpoint` if it is a plain `tcp/<host>:<port>` or `tls/<host>:<port>` locator, else raise ValueError.

    Other protocols, metadata (`?...`) and interface suffixes (`#...`) are refused.

    >>> check_endpoint("tls/10.0.0.5:7447")
    'tls/10.0.0.5:7447'
    """
    match = _ENDPOINT.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None or int(match["port"]) > 65535:
        raise ValueError(
            f"endpoint {endpoint!r}: expected tcp/<host>:<port> or tls/<host>:<port>, e.g. tcp/127.0.0.1:7447"
        )
    return endpoint


def split_endpoint(endpoint: str) -> tuple[str, str, int]:
    """(protocol, host without IPv6 brackets, port) of a valid endpoint.

    >>> split_endpoint("tcp/[::1]:80")
    ('tcp', '::1', 80)
    """
    match = _ENDPOINT.fullmatch(check_endpoint(endpoint))
    return match["protocol"], match["host"].strip("[]"), int(match["port"])


def make_endpoint(protocol: str, host: str, port: int) -> str:
    """The endpoint `protocol/host:port`, with an IPv6 host in brackets; ValueError when it is not a valid one.

    >>> make_endpoint("tls", "fd00::7", 7447)
    'tls/[fd00::7]:7447'
    """
    host = host.strip("[]")
    return check_endpoint(f"{protocol}/[{host}]:{port}" if ":" in host else f"{protocol}/{host}:{port}")


def is_wildcard(host: str) -> bool:
    """Whether binding `host` listens on every interface (0.0.0.0, ::, [::]).

    >>> is_wildcard("[::]"), is_wildcard("10.0.0.1")
    (True, False)
    """
    return host.strip() in WILDCARDS


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host` that was free a moment ago (bound to port 0, then released)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((host.strip("[]"), 0))
        return sock.getsockname()[1]


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A `tcp/<host>:<port>` endpoint on a port that was free a moment ago (bound to port 0, then released)."""
    return make_endpoint("tcp", host, free_port(host))


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of one TLS session: the CA it trusts, its own certificate and key, and whether both ends show one.

    A listener needs `certificate` and `private_key`; a connecting session needs them only with
    `mtls`, which makes listeners refuse sessions that present no certificate signed by `root_ca`.
    """

    root_ca: str
    certificate: str = ""
    private_key: str = ""
    mtls: bool = False

    def __post_init__(self):
        if not self.root_ca:
            raise ValueError("TLS needs root_ca, the PEM file of the CA the sessions trust")
        if bool(self.certificate) != bool(self.private_key):
            raise ValueError("TLS: certificate and private_key go together")
        if self.mtls and not self.certificate:
            raise ValueError("mTLS: every session presents a certificate, so it needs certificate and private_key")

    def check_files(self) -> None:
        """FileNotFoundError naming the first PEM file that is not there."""
        for what, path in (("root_ca", self.root_ca), ("certificate", self.certificate), ("private_key", self.private_key)):
            if path and not Path(path).is_file():
                raise FileNotFoundError(f"TLS {what}: no file {path}")
