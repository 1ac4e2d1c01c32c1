"""A scriptable HTTP server that records every request: to play a flaky cloud and to inspect what the
robot sends. Real sockets and real HTTP; only the cloud's behaviour is scripted."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest


@dataclass
class Seen:
    method: str
    path: str
    headers: dict[str, str]
    body: bytes


@dataclass
class FakeCloud:
    """``script(seen) -> (status, headers, body bytes)`` answers each request."""

    script: Callable[[Seen], tuple[int, dict, bytes]]
    requests: list[Seen] = field(default_factory=list)
    server: ThreadingHTTPServer | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"


def json_reply(status: int, body: dict, headers: dict | None = None) -> tuple[int, dict, bytes]:
    return status, {"Content-Type": "application/json", **(headers or {})}, json.dumps(body).encode()


@pytest.fixture
def fake_cloud():
    clouds = []

    def make(script) -> FakeCloud:
        cloud = FakeCloud(script)

        class Handler(BaseHTTPRequestHandler):
            def _any(self) -> None:
                n = int(self.headers.get("Content-Length") or 0)
                seen = Seen(self.command, self.path, dict(self.headers), self.rfile.read(n) if n else b"")
                cloud.requests.append(seen)
                status, headers, body = cloud.script(seen)
                self.send_response(status)
                for k, v in headers.items():
                    self.send_header(k, v)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            do_GET = do_POST = do_PUT = do_DELETE = _any

            def log_message(self, *args) -> None:
                pass

        cloud.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=cloud.server.serve_forever, daemon=True).start()
        clouds.append(cloud)
        return cloud

    yield make
    for c in clouds:
        c.server.shutdown()
        c.server.server_close()
