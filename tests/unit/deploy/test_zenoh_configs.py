"""deploy/zenoh/: Zenoh itself accepts both router configs, and the mTLS + ACL one grants what it says.

The ACL check opens a real router with deploy/zenoh/mtls-acl.json5 (only its endpoint and
certificate paths changed) on 127.0.0.1, with a throwaway CA and one certificate per role.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import threading
import time
from pathlib import Path

import pytest

from distpatrol.transport.endpoints import free_tcp_endpoint
from distpatrol.transport.keys import Keys

zenoh = pytest.importorskip("zenoh")

ZENOH = Path(__file__).resolve().parents[3] / "deploy" / "zenoh"
KEYS = Keys("cluster")  # run.name of configs/cluster.yaml, the prefix mtls-acl.json5 grants on
ROLES = ("worker", "replay", "learner", "driver")


def _config(name: str):
    return zenoh.Config.from_file(str(ZENOH / name))


def _get(config, key: str):
    return json.loads(config.get_json(key))


@pytest.mark.parametrize("name", ["router.json5", "mtls-acl.json5"])
def test_zenoh_accepts_the_router_config_and_it_stays_off_multicast(name):
    config = _config(name)
    assert _get(config, "mode") == "router"
    endpoints = _get(config, "listen/endpoints")
    assert endpoints and all(not any(w in e for w in ("0.0.0.0", "[::]")) for e in endpoints), endpoints
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/enabled") is False
    assert _get(config, "transport/link/rx/max_message_size") == 64 * 2**20


def test_the_mtls_config_requires_client_certificates_and_denies_by_default():
    config = _config("mtls-acl.json5")
    assert all(e.startswith("tls/") for e in _get(config, "listen/endpoints"))
    assert _get(config, "transport/link/protocols") == ["tls"]
    tls = _get(config, "transport/link/tls")
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True and tls["close_link_on_expiration"] is True
    acl = _get(config, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert all(s["cert_common_names"] and not s.get("zids") for s in subjects.values())  # granted by certificate, never ZID
    for policy in acl["policies"]:  # every policy names rules and subjects that exist
        assert set(policy["rules"]) <= set(rules) and set(policy["subjects"]) <= set(subjects)
    # only the learner's policy lets a client put params, only the replay service's put credits
    def writers(key: str) -> set[str]:
        return {
            s for p in acl["policies"] for s in p["subjects"] for r in p["rules"]
            if "put" in rules[r]["messages"] and "ingress" in rules[r]["flows"]
            and any(zenoh.KeyExpr(k).intersects(zenoh.KeyExpr(key)) for k in rules[r]["key_exprs"])
        }
    assert writers(KEYS.params("qnet")) == {"learner"}
    assert writers(KEYS.credits) == {"replay"}
    # every key a rule names is one of the run's (keys.py layout)
    for rule in rules.values():
        assert all(k.startswith(KEYS.prefix + "/") for k in rule["key_exprs"]), rule["id"]


def test_zenoh_rejects_an_unknown_key_in_a_broken_copy():
    text = (ZENOH / "mtls-acl.json5").read_text().replace("enable_mtls:", "enable_mutual_tls:")
    with pytest.raises(Exception, match="enable_mutual_tls"):
        zenoh.Config.from_json5(text)


# --- a real router with the ACL --------------------------------------------------------------


def _certificates(folder: Path) -> dict[str, tuple[Path, Path]]:
    """A CA and one (certificate, key) pair per role plus the router's, as PEM files under `folder`."""
    x509 = pytest.importorskip("cryptography.x509")
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC)

    def name(cn: str):
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def write(stem: str, cert, key) -> tuple[Path, Path]:
        cert_path, key_path = folder / f"{stem}.pem", folder / f"{stem}-key.pem"
        cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        key_path.write_bytes(key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
        key_path.chmod(0o600)
        return cert_path, key_path

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder().subject_name(name("distpatrol test CA")).issuer_name(name("distpatrol test CA"))
        .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(hours=1))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
                                     key_encipherment=False, data_encipherment=False, key_agreement=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    files = {"ca": write("ca", ca, ca_key)}
    for stem in ("router", *ROLES):
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (
            x509.CertificateBuilder().subject_name(name("localhost" if stem == "router" else f"{stem}.distpatrol"))
            .issuer_name(ca.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(hours=1))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH if stem == "router" else ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        )
        if stem == "router":
            builder = builder.add_extension(x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
        files[stem] = write(stem, builder.sign(ca_key, hashes.SHA256()), key)
    return files


class Inbox:
    """Payloads received by one subscriber."""

    def __init__(self):
        self.payloads: list[bytes] = []
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self.lock:
            self.payloads.append(sample.payload.to_bytes())

    def has(self, payload: bytes) -> bool:
        with self.lock:
            return payload in self.payloads


def _until(ready, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while not ready():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.zenoh
def test_with_mtls_and_the_acl_only_the_learner_puts_params_and_workers_put_transitions(tmp_path):
    files = _certificates(tmp_path)
    port = free_tcp_endpoint().rsplit(":", 1)[1]
    router_config = _config("mtls-acl.json5")
    router_config.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for field, path in (("root_ca_certificate", files["ca"][0]), ("listen_certificate", files["router"][0]),
                        ("listen_private_key", files["router"][1])):
        router_config.insert_json5(f"transport/link/tls/{field}", json.dumps(str(path)))

    def client(role: str):
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
        config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(files["ca"][0])))
        config.insert_json5("transport/link/tls/connect_certificate", json.dumps(str(files[role][0])))
        config.insert_json5("transport/link/tls/connect_private_key", json.dumps(str(files[role][1])))
        config.insert_json5("transport/link/tls/enable_mtls", "true")  # without it the client sends no certificate
        return zenoh.open(config)

    router = zenoh.open(router_config)
    sessions = []
    try:
        worker, replay, learner, driver = sessions = [client(role) for role in ROLES]
        assert _until(lambda: all(s.info.routers_zid() for s in sessions)), "a client did not connect over mTLS"
        params, transitions = KEYS.params("qnet"), KEYS.transitions(0)
        at_driver, at_worker, at_replay, credits_at_worker = Inbox(), Inbox(), Inbox(), Inbox()
        subscribers = [
            driver.declare_subscriber(params, at_driver), worker.declare_subscriber(params, at_worker),
            worker.declare_subscriber(KEYS.credits, credits_at_worker),
            replay.declare_subscriber(KEYS.transitions_all, at_replay),
            replay.declare_queryable(KEYS.sample, lambda query: query.reply(query.key_expr, b"a-batch")),
        ]

        def sample(session) -> list[bytes]:
            return [r.ok.payload.to_bytes() for r in session.get(KEYS.sample, payload=b"request", timeout=2.0) if r.ok]

        def delivered(session, key: str, payload: bytes, inboxes: list[Inbox]) -> bool:
            def put_and_check() -> bool:
                session.put(key, payload)
                return all(i.has(payload) for i in inboxes)
            return _until(put_and_check)

        # allowed: the learner's params reach the driver and the workers; a worker's transitions reach replay
        assert delivered(learner, params, b"learner-weights", [at_driver, at_worker])
        assert delivered(worker, transitions, b"worker-steps", [at_replay])
        assert delivered(replay, KEYS.credits, b"replay-credits", [credits_at_worker])
        # denied: a worker putting params, the learner putting transitions (a session's own subscribers
        # see its puts without the router, so each forgery is checked at another session)
        for _ in range(20):
            worker.put(params, b"forged-by-worker")
            learner.put(transitions, b"forged-by-learner")
            learner.put(KEYS.credits, b"forged-credits")
            time.sleep(0.05)
        assert delivered(learner, params, b"learner-weights-2", [at_driver])  # the route is still up...
        assert not at_driver.has(b"forged-by-worker")  # ...yet nothing forged came through it
        assert not at_replay.has(b"forged-by-learner") and not credits_at_worker.has(b"forged-credits")
        # the learner's sample requests reach the replay service's queryable; a worker's do not
        assert _until(lambda: sample(learner) == [b"a-batch"])
        assert sample(worker) == []
        for sub in subscribers:
            sub.undeclare()
    finally:
        for session in sessions:
            session.close()
        router.close()


@pytest.mark.zenoh
def test_a_client_without_a_certificate_of_the_ca_cannot_connect(tmp_path):
    files = _certificates(tmp_path)
    port = free_tcp_endpoint().rsplit(":", 1)[1]
    router_config = _config("mtls-acl.json5")
    router_config.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for field, path in (("root_ca_certificate", files["ca"][0]), ("listen_certificate", files["router"][0]),
                        ("listen_private_key", files["router"][1])):
        router_config.insert_json5(f"transport/link/tls/{field}", json.dumps(str(path)))
    router = zenoh.open(router_config)
    try:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("connect/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
        config.insert_json5("connect/timeout_ms", "1500")
        config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(files["ca"][0])))
        with pytest.raises(zenoh.ZError):  # a client cannot open a session without a router
            zenoh.open(config).close()
    finally:
        router.close()
