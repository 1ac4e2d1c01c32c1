"""The robot's HTTP client for the cloud: retries with backoff, clear errors, no data ever sent.

Connection errors, 5xx answers and 429 (a rate limit) are retried with exponential backoff and jitter
(urllib3's ``Retry`` mounted on a requests session), waiting at least what ``Retry-After`` says; any other
4xx is never retried. POST is retried too because every upload
carries an ``Idempotency-Key``: the server answers a replay with the first response and stores one row.
The only bodies this client sends are a wire-format model (multipart, with small form fields) and small
JSON; it has no method that takes a file path, an image or a dataset.

TLS: the server's certificate is always verified, against the system's trust store or, for a cloud with
a private CA (``docker compose``'s proxy makes one), against ``ca_bundle`` (``fil-robot --ca-bundle``,
``FIL_CA_BUNDLE``). There is no way to turn verification off; a certificate that does not verify raises
:class:`CloudCertificateError` at once (never retried), naming the bundle it was checked against.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

import requests
from requests.adapters import HTTPAdapter
from urllib3.util.retry import Retry

from fil.wire import policy_decode
from robot_client.errors import RobotError, RobotUsageError

RETRY_STATUSES = (429, 500, 502, 503, 504)  # 429: the cloud's rate limit; its Retry-After is honoured


class CloudError(RobotError):
    """The cloud answered with an error (4xx, or 5xx after the retries)."""

    def __init__(self, status: int, code: str, message: str, url: str) -> None:
        self.status, self.code, self.message, self.url = status, code, message, url
        super().__init__(f"{status} {code}: {message} ({url})")


class CloudUnreachable(RobotError):
    """No answer after the retries."""

    def __init__(self, url: str, cause: Exception) -> None:
        self.url = url
        super().__init__(f"the cloud at {url} is unreachable after retries: {type(cause).__name__}: {cause}")


class CloudCertificateError(RobotError):
    """The cloud's TLS certificate did not verify against the CA bundle in use: not retried."""

    def __init__(self, url: str, ca_bundle: str | None, cause: Exception) -> None:
        self.url, self.ca_bundle = url, ca_bundle
        against = f"the CA bundle {ca_bundle}" if ca_bundle else "the system's trust store (no --ca-bundle given)"
        super().__init__(
            f"the cloud at {url} presented a TLS certificate that does not verify against {against}; give the CA "
            f"that signed it with --ca-bundle or FIL_CA_BUNDLE (a docker compose cloud's is certs/ca.pem in its "
            f"certs volume): {_reason(cause)}"
        )


def _reason(cause: Exception) -> str:
    """The innermost reason of a requests/urllib3 error chain (the SSL verify failure), not its wrapping."""
    text = str(cause)
    m = re.search(r"(certificate verify failed: [^(')]*|Hostname mismatch[^(')]*|\[SSL[^\]]*\][^(')]*)", text)
    return (m.group(1) if m else text[:300]).strip()


def ca_bundle_check(path: str | None) -> str | None:
    """``path`` when it names a readable file of PEM certificates (or is None); a clear error otherwise."""
    if path is None or path == "":
        return None
    p = Path(path)
    if not p.is_file():
        raise RobotUsageError(f"the CA bundle {path} (--ca-bundle / FIL_CA_BUNDLE) is not a file")
    head = p.read_bytes()[:1_000_000]
    if b"-----BEGIN CERTIFICATE-----" not in head:
        raise RobotUsageError(f"the CA bundle {path} (--ca-bundle / FIL_CA_BUNDLE) holds no PEM certificate")
    return str(p)


class NoGuideYet(CloudError):
    pass


@dataclass(frozen=True)
class Guide:
    sensor: str
    round: int
    sha256: str
    data: bytes | None  # None when unchanged since the ETag we had
    meta: dict


def _retry(total: int, backoff: float) -> Retry:
    return Retry(
        total=total,
        connect=total,
        read=total,
        status=total,
        other=0,
        backoff_factor=backoff,
        backoff_jitter=backoff,
        backoff_max=30.0,
        status_forcelist=RETRY_STATUSES,
        allowed_methods=frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"}),
        raise_on_status=False,
        respect_retry_after_header=True,
    )


class ApiSession:
    """The plumbing both clients share: one requests session with the retries, the cloud's error body turned
    into :class:`CloudError`, no answer into :class:`CloudUnreachable`."""

    def __init__(
        self,
        url: str,
        *,
        retries: int = 5,
        backoff: float = 0.5,
        timeout: float = 60,
        ca_bundle: str | None = None,
    ) -> None:
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.ca_bundle = ca_bundle_check(ca_bundle)
        self.session = requests.Session()
        self.session.verify = self.ca_bundle or True  # verified always: the bundle given, else the system's
        adapter = HTTPAdapter(max_retries=_retry(retries, backoff))
        self.session.mount("http://", adapter)
        self.session.mount("https://", adapter)

    def _request(self, method: str, path: str, **kw) -> requests.Response:
        url = f"{self.url}/api/v1/{path.lstrip('/')}"
        try:
            # verify given per request: a session's own is overridden by REQUESTS_CA_BUNDLE in the environment
            resp = self.session.request(method, url, timeout=self.timeout, verify=self.session.verify, **kw)
        except requests.exceptions.RetryError as e:  # 5xx until the retries ran out
            raise CloudError(503, "unavailable", f"the cloud kept failing: {e}", url) from None
        except requests.exceptions.SSLError as e:  # before ConnectionError, its base: never retried
            raise CloudCertificateError(self.url, self.ca_bundle, e) from None
        except requests.exceptions.ConnectionError as e:
            raise CloudUnreachable(self.url, e) from None
        except requests.exceptions.Timeout as e:
            raise CloudUnreachable(self.url, e) from None
        if resp.status_code >= 400:
            try:
                err = resp.json()["error"]
                code, message = err.get("code", "error"), err.get("message", resp.reason)
            except (ValueError, KeyError, TypeError):
                code, message = "error", resp.text[:300] or resp.reason
            cls = NoGuideYet if resp.status_code == 404 and path.startswith(("guides/", "rounds/")) else CloudError
            raise cls(resp.status_code, code, message, url)
        return resp

    def _json(self, method: str, path: str, body: dict | None = None) -> dict:
        kw = {}
        if body is not None:
            kw["data"] = json.dumps(body).encode()
            kw["headers"] = {"Content-Type": "application/json"}
        return self._request(method, path, **kw).json()


class CloudClient(ApiSession):
    """A robot's client: its Bearer token; it sends only wire-format models and small JSON."""

    def __init__(self, url: str, token: str | None, **kw) -> None:
        super().__init__(url, **kw)
        if token:
            self.session.headers["Authorization"] = f"Bearer {token}"

    # ---- the API -------------------------------------------------------------------------------------
    def me(self) -> dict:
        return self._json("GET", "robots/me/")

    def health(self) -> dict:
        return self._json("GET", "health/")

    def upload(
        self,
        model: bytes,
        *,
        sensor: str,
        preset: str,
        metrics: dict[str, float],
        key: str,
        feature_stats: dict | None = None,
    ) -> dict:
        """Send a model in the wire format (checked here first, so that nothing else can be sent), with its
        feature statistics (:class:`fil.ood.FeatureStats` as JSON) if given: summaries, never frames."""
        policy_decode(model, expected_sensor=sensor, expected_preset=preset)
        files = {"file": ("model.safetensors", model, "application/octet-stream")}
        form = {"sensor": sensor, "preset": preset, "metrics": json.dumps(metrics)}
        if feature_stats is not None:
            form["feature_stats"] = json.dumps(feature_stats)
        return self._request("POST", "uploads/", files=files, data=form, headers={"Idempotency-Key": key}).json()

    def upload_get(self, upload_id: int) -> dict:
        return self._json("GET", f"uploads/{upload_id}/")

    def round_get(self, round_id: int) -> dict:
        return self._json("GET", f"rounds/{round_id}/")

    def guide_meta(self, sensor: str, round_id: int | None = None) -> dict:
        path = f"rounds/{round_id}/guides/{sensor}/" if round_id else f"guides/{sensor}/"
        try:
            return self._json("GET", path)
        except NoGuideYet as e:
            message = f"no {sensor} guide published yet; run again after a fusion round ({e.message})"
            raise NoGuideYet(e.status, e.code, message, e.url) from None

    def guide_fetch(self, sensor: str, round_id: int | None = None, etag: str | None = None) -> Guide:
        """The guide's weights, verified (sha256 and the strict decoder); data None if the ETag still holds."""
        meta = self.guide_meta(sensor, round_id)
        path = f"rounds/{meta['round']}/guides/{sensor}/weights/"
        headers = {"If-None-Match": etag} if etag else {}
        resp = self._request("GET", path, headers=headers)
        if resp.status_code == 304:
            return Guide(sensor, meta["round"], meta["sha256"], None, meta)
        data = resp.content
        sha = hashlib.sha256(data).hexdigest()
        if sha != meta["sha256"] or resp.headers.get("ETag", "").strip('"') not in ("", sha):
            raise CloudError(
                502, "sha256_mismatch", f"guide bytes hash to {sha}, the cloud said {meta['sha256']}", path
            )
        policy_decode(data, expected_sensor=sensor)  # raises WireFormatError: the guide is refused, not kept
        return Guide(sensor, meta["round"], sha, data, meta)
