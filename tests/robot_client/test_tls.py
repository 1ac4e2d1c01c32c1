"""The robot's client over real TLS: a loopback HTTPS server with a CA made for the test (openssl). The
certificate is always verified: against ``ca_bundle`` when given, else the system's trust store; a
certificate that does not verify is refused at once with a message naming the bundle (issue 37)."""

from __future__ import annotations

import os
import shutil
import ssl
import subprocess
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from robot_client.errors import RobotUsageError
from robot_client.http import CloudCertificateError, CloudClient

pytestmark = pytest.mark.skipif(
    shutil.which("openssl") is None and os.environ.get("CI") != "true", reason="needs the openssl command"
)


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], capture_output=True, check=True)


def _ca(folder: Path, name: str) -> tuple[Path, Path]:
    key, pem = folder / f"{name}.key", folder / f"{name}.pem"
    _openssl(
        *("req", "-x509", "-new", "-nodes", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-days", "1"),
        *("-subj", f"/CN={name}", "-keyout", str(key), "-out", str(pem)),
        *("-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign"),
    )
    return pem, key


@pytest.fixture(scope="module")
def tls_cloud(tmp_path_factory):
    """(url, the CA that signed its certificate, another CA) for an HTTPS server answering /api/v1/health/."""
    d = tmp_path_factory.mktemp("tls")
    ca, ca_key = _ca(d, "ca")
    other, _ = _ca(d, "other")
    _openssl(
        *("req", "-new", "-nodes", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-subj", "/CN=localhost"),
        *("-keyout", str(d / "server.key"), "-out", str(d / "server.csr")),
    )
    (d / "ext.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n")
    _openssl(
        *("x509", "-req", "-in", str(d / "server.csr"), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial"),
        *("-days", "1", "-extfile", str(d / "ext.cnf"), "-out", str(d / "server.pem")),
    )

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = b'{"ok": true}'
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(d / "server.pem", d / "server.key")
    server.socket = ctx.wrap_socket(server.socket, server_side=True)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"https://127.0.0.1:{server.server_address[1]}", ca, other
    finally:
        server.shutdown()
        server.server_close()


def test_the_cloud_s_own_ca_gets_through(tls_cloud):
    url, ca, _ = tls_cloud
    assert CloudClient(url, "fil_x.y", ca_bundle=str(ca), retries=0).health() == {"ok": True}


def test_another_ca_is_refused_at_once_naming_the_bundle(tls_cloud):
    url, _, other = tls_cloud
    with pytest.raises(CloudCertificateError, match="certificate verify failed") as e:
        CloudClient(url, "fil_x.y", ca_bundle=str(other), retries=5, backoff=5).health()  # never retried
    assert f"does not verify against the CA bundle {other}" in str(e.value) and "--ca-bundle" in str(e.value)


def test_without_a_bundle_the_system_trust_store_refuses_a_private_ca(tls_cloud, monkeypatch):
    url, _, _ = tls_cloud
    monkeypatch.delenv("REQUESTS_CA_BUNDLE", raising=False)
    monkeypatch.delenv("CURL_CA_BUNDLE", raising=False)
    with pytest.raises(CloudCertificateError, match="the system's trust store"):
        CloudClient(url, "fil_x.y", retries=0).health()


def test_the_bundle_given_wins_over_the_environment_s(tls_cloud, monkeypatch):
    url, ca, other = tls_cloud
    monkeypatch.setenv("REQUESTS_CA_BUNDLE", str(other))  # requests would let this override a session's verify
    assert CloudClient(url, "fil_x.y", ca_bundle=str(ca), retries=0).health() == {"ok": True}


def test_a_bundle_that_is_no_certificate_file_is_a_usage_error(tmp_path):
    with pytest.raises(RobotUsageError, match="is not a file"):
        CloudClient("https://127.0.0.1:1", "t", ca_bundle=str(tmp_path / "missing.pem"))
    key = tmp_path / "a.key"
    key.write_text("-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n")
    with pytest.raises(RobotUsageError, match="holds no PEM certificate"):
        CloudClient("https://127.0.0.1:1", "t", ca_bundle=str(key))
