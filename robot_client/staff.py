"""The staff client: what an operator does over the cloud's staff API, beside the robots' client.

    staff = StaffClient("http://127.0.0.1:8000", ("operator", password))
    token = staff.robot_create("car-1", "rgb")["token"]
    r = staff.round_start(rule="median", epochs=2)
    r = staff.round_wait(r["id"], on_change=print)       # published, degraded or failed
    staff.round_rerun(r["id"])                           # a failed (or stale) round, again

It shares the robots' plumbing (retries with backoff, the cloud's error body as :class:`CloudError`), and
authenticates as a staff user: its password once, then a staff token (HTTP Basic where the cloud has
none). The demo, the cloud benchmark and the integration tests drive the cloud through it. It never
imports the server.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import requests

from robot_client.errors import Pending
from robot_client.http import ApiSession, CloudError

ENDED = ("published", "degraded", "failed")  # a round in one of these states does not change any more


class StaffClient(ApiSession):
    """Its password is sent once, for a staff token (``POST staff/token/``) that every later request carries
    (``Authorization: Staff <token>``) and that is fetched again when it expires: HTTP Basic on every
    request would cost the cloud a password hash (about a second of CPU) per poll. A cloud without the
    endpoint gets HTTP Basic, as before."""

    def __init__(self, url: str, auth: tuple[str, str], **kw) -> None:
        super().__init__(url, **kw)
        self._auth = auth
        self._token: str | None = None
        self._basic = False  # the cloud has no staff tokens: Basic on every request

    def _login(self) -> None:
        try:
            body = super()._request("POST", "staff/token/", auth=self._auth).json()
        except CloudError as e:
            if e.status != 404:
                raise
            self._basic = True
            return
        token = body.get("token") if isinstance(body, dict) else None
        if not isinstance(token, str) or not token:
            raise CloudError(502, "bad_staff_token", f"the cloud's staff token answer has no token: {body!r:.200}", "")
        self._token = token
        self.session.headers["Authorization"] = f"Staff {self._token}"

    def _request(self, method: str, path: str, **kw) -> requests.Response:
        if self._basic:
            return super()._request(method, path, auth=self._auth, **kw)
        if self._token is None:
            self._login()
            return self._request(method, path, **kw)
        try:
            return super()._request(method, path, **kw)
        except CloudError as e:
            if e.status != 401:
                raise
            self._token = None  # expired, or the password changed: once more with a fresh token
            self.session.headers.pop("Authorization", None)
            self._login()
            return super()._request(method, path, **({"auth": self._auth} if self._basic else {}), **kw)

    # ---- robots and their tokens ---------------------------------------------------------------------
    def robot_create(self, name: str, sensor: str) -> dict:
        """A new robot; the answer carries its token, shown this once."""
        return self._json("POST", "robots/", {"name": name, "sensor": sensor})

    def robots(self) -> list[dict]:
        return self._pages("robots/")

    def robot_token_rotate(self, robot_id: int) -> dict:
        """A new token for the robot (the old one stops working); the answer carries it."""
        return self._json("POST", f"robots/{robot_id}/token/")

    def robot_token_revoke(self, robot_id: int) -> None:
        """The robot's token stops working; it gets no new one."""
        self._request("DELETE", f"robots/{robot_id}/token/")

    # ---- uploads ---------------------------------------------------------------------------------------
    def uploads(self, limit: int = 100) -> list[dict]:
        """Every upload, newest first."""
        return self._pages(f"uploads/?limit={limit}")

    def uploads_count(self) -> int:
        return int(self._json("GET", "uploads/?limit=1")["count"])

    # ---- rounds ----------------------------------------------------------------------------------------
    def round_start(self, **body: object) -> dict:
        """Start a fusion round: ``rule``, ``epochs``, ``preset``, ``sensors``, ``uploads`` (ids), ``l2``, as
        the API takes them; left out, the cloud's settings decide (every active robot's newest upload)."""
        return self._json("POST", "rounds/", {k: v for k, v in body.items() if v is not None})

    def round_get(self, round_id: int) -> dict:
        return self._json("GET", f"rounds/{round_id}/")

    def rounds(self) -> list[dict]:
        return self._pages("rounds/")

    def round_rerun(self, round_id: int) -> dict:
        return self._json("POST", f"rounds/{round_id}/rerun/")

    def round_wait(
        self,
        round_id: int,
        timeout: float = 3600,
        poll: float = 1.0,
        on_change: Callable[[str], None] | None = None,
        check: Callable[[], None] | None = None,
    ) -> dict:
        """Poll until the round has ended (published, degraded or failed) and return it; ``on_change`` gets a
        line each time its state or stage changes. :class:`Pending` if it has not ended after ``timeout``.
        ``check`` is called before each poll; what it raises ends the wait (a dead worker, say)."""
        deadline, said = time.monotonic() + timeout, ""
        while True:
            if check is not None:
                check()
            d = self.round_get(round_id)
            stage, frac = d["progress"].get("stage", ""), d["progress"].get("fraction", 0)
            line = f"round {round_id}: {d['state']}, {stage} {100 * frac:.0f}%"
            if on_change is not None and line != said:
                on_change(line)
            said = line
            if d["state"] in ENDED:
                return d
            if time.monotonic() > deadline:
                raise Pending(f"round {round_id} has not ended after {timeout:.0f} s ({line})")
            time.sleep(poll)

    # ---- guides ----------------------------------------------------------------------------------------
    def guide(self, sensor: str, round_id: int | None = None) -> dict:
        """A guide's description (the newest published one for the sensor, or a round's)."""
        return self._json("GET", f"rounds/{round_id}/guides/{sensor}/" if round_id else f"guides/{sensor}/")

    def health(self) -> dict:
        """The health check with the staff's details (components, the workers)."""
        return self._json("GET", "health/")

    # ---- plumbing ----------------------------------------------------------------------------------------
    def _pages(self, path: str) -> list[dict]:
        """Every item of a paginated list (follows ``next``)."""
        items: list[dict] = []
        page = self._json("GET", path)
        while True:
            items += page["results"]
            if not page.get("next"):
                return items
            nxt = page["next"]
            page = self._json("GET", nxt[nxt.index("/api/v1/") + len("/api/v1/") :])
