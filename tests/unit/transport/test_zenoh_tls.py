"""ZenohTransport over tls/ endpoints with a throwaway CA per test: the Zenoh 1.x keys, a message, mTLS refusing strangers."""

from __future__ import annotations

import json
import time

import pytest

from distpatrol.transport.endpoints import TlsFiles, check_endpoint, free_port, is_wildcard, make_endpoint, split_endpoint

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("cryptography")

from distpatrol.testing.tls import make_pki  # noqa: E402
from distpatrol.transport.zenoh import ZenohTransport, _tls_settings  # noqa: E402

KEY = "distpatrol/tls/transitions/0"
REFUSED_WAIT_S = 2.5  # long enough for a handshake on loopback to have happened (it takes milliseconds)


def test_tls_endpoints_are_accepted_and_built_like_tcp_ones():
    assert check_endpoint("tls/10.0.0.5:7447") == "tls/10.0.0.5:7447"
    assert split_endpoint("tls/[fd00::1]:7447") == ("tls", "fd00::1", 7447)
    assert make_endpoint("tls", "[fd00::1]", 1) == "tls/[fd00::1]:1" and make_endpoint("tcp", "h.internal", 2) == "tcp/h.internal:2"
    assert is_wildcard("0.0.0.0") and is_wildcard("::") and not is_wildcard("127.0.0.1")
    for bad in ("quic/10.0.0.5:7447", "tls/10.0.0.5", "tls/10.0.0.5:1?x"):
        with pytest.raises(ValueError, match="tls/<host>:<port>"):
            check_endpoint(bad)


def test_tls_files_go_together():
    with pytest.raises(ValueError, match="root_ca"):
        TlsFiles("")
    with pytest.raises(ValueError, match="together"):
        TlsFiles("ca.pem", certificate="me.pem")
    with pytest.raises(ValueError, match="mTLS"):
        TlsFiles("ca.pem", mtls=True)
    with pytest.raises(FileNotFoundError, match="TLS root_ca: no file"):
        TlsFiles("/nonexistent/ca.pem").check_files()


def test_the_settings_are_zenoh_1x_keys_zenoh_accepts(tmp_path):
    files = make_pki(tmp_path, {"replay": ("replay.distpatrol", ["127.0.0.1"])})
    tls = TlsFiles(str(files["ca"][0]), str(files["replay"][0]), str(files["replay"][1]), mtls=True)
    settings = _tls_settings(["tls/127.0.0.1:7447"], tls, listening=True)
    link = "transport/link/tls/"
    assert settings["transport/link/protocols"] == ["tls"]
    assert settings[link + "root_ca_certificate"] == tls.root_ca and settings[link + "enable_mtls"] is True
    assert settings[link + "listen_certificate"] == settings[link + "connect_certificate"] == tls.certificate
    assert settings[link + "listen_private_key"] == settings[link + "connect_private_key"] == tls.private_key
    assert settings[link + "verify_name_on_connect"] is True and settings[link + "close_link_on_expiration"] is True
    config = zenoh.Config()
    for key, value in settings.items():
        config.insert_json5(key, json.dumps(value))
        assert json.loads(config.get_json(key)) == value
    assert _tls_settings(["tcp/127.0.0.1:1"], None, listening=True) == {}
    with pytest.raises(ValueError, match="every endpoint must be tls"):
        _tls_settings(["tls/127.0.0.1:1", "tcp/127.0.0.1:2"], tls, listening=True)
    with pytest.raises(ValueError, match="need tls="):
        _tls_settings(["tls/127.0.0.1:1"], None, listening=False)
    with pytest.raises(ValueError, match="listening over TLS"):
        _tls_settings(["tls/127.0.0.1:1"], TlsFiles(tls.root_ca), listening=True)


@pytest.fixture
def pki(tmp_path):
    """A CA with a listener's certificate (for 127.0.0.1) and a worker's, plus a worker certificate of another CA."""
    ours = make_pki(tmp_path / "ours", {"replay": ("replay.distpatrol", ["127.0.0.1"]), "worker": ("worker.distpatrol", [])})
    theirs = make_pki(tmp_path / "theirs", {"worker": ("worker.distpatrol", [])})
    return ours, theirs


def _tls(files, stem: str | None, *, mtls: bool, ca=None) -> TlsFiles:
    ca = str((ca or files)["ca"][0])
    if stem is None:
        return TlsFiles(ca, mtls=False)
    return TlsFiles(ca, str(files[stem][0]), str(files[stem][1]), mtls=mtls)


class Listener:
    """A TLS listener keeping what arrives on KEY."""

    def __init__(self, tls: TlsFiles):
        self.endpoint = f"tls/127.0.0.1:{free_port()}"
        self.got: list[bytes] = []
        self.transport = ZenohTransport(listen=[self.endpoint], tls=tls)
        self.transport.subscribe(KEY, lambda key, payload: self.got.append(payload))

    def delivered(self, tls: TlsFiles, payload: bytes, wait_s: float) -> bool:
        """Whether a session with `tls` connects and its put arrives here."""
        with ZenohTransport(connect=[self.endpoint], tls=tls) as sender:
            if not sender.wait_for_peers(1, wait_s):
                return False
            publisher = sender.publisher(KEY)
            assert publisher.wait_matching(10.0)
            publisher.put(payload)
            deadline = time.monotonic() + 10.0
            while payload not in self.got and time.monotonic() < deadline:
                time.sleep(0.01)
            return payload in self.got


@pytest.mark.zenoh
@pytest.mark.parametrize("mtls", [False, True])
def test_two_transports_exchange_a_message_over_tls(pki, mtls):
    ours, _ = pki
    listener = Listener(_tls(ours, "replay", mtls=mtls))
    try:
        client = _tls(ours, "worker" if mtls else None, mtls=mtls)  # without mTLS the client shows no certificate
        assert listener.delivered(client, b"over-tls", 10.0)
        assert listener.transport.handler_errors == 0
    finally:
        listener.transport.close()


@pytest.mark.zenoh
def test_with_mtls_a_client_without_a_certificate_of_the_ca_is_refused(pki):
    ours, theirs = pki
    listener = Listener(_tls(ours, "replay", mtls=True))
    try:
        assert not listener.delivered(_tls(ours, None, mtls=False), b"no-certificate", REFUSED_WAIT_S)
        stranger = TlsFiles(str(ours["ca"][0]), str(theirs["worker"][0]), str(theirs["worker"][1]), mtls=True)
        assert not listener.delivered(stranger, b"other-ca", REFUSED_WAIT_S)
        with ZenohTransport(connect=[listener.endpoint.replace("tls/", "tcp/")]) as plain:  # no TLS at all
            assert not plain.wait_for_peers(1, REFUSED_WAIT_S)
        assert listener.delivered(_tls(ours, "worker", mtls=True), b"member", 10.0)  # the listener still serves
        assert listener.got == [b"member"]
    finally:
        listener.transport.close()
