"""`docker compose up` for real, checked from the host: the project's docker-compose.yml (plus an override
such as docker-compose.local.yml) with small robot settings, against a Docker engine that already has the
images (scripts/docker-local.sh compose-test builds them and runs this).

It waits until the three robots have uploaded, a round has published a guide for every sensor and each
robot has transferred onto a guide (every robot container exits 0 having done so, without a restart), then
checks through the proxy's published ports, over HTTPS verified against the CA the proxy made: health,
rounds and guides over the API, the admin login page, Flower with its basic auth, and the worker's own
healthcheck. And the TLS front: the web service publishes no port; plain HTTP to the API is refused with
`https_required` and the admin is redirected to HTTPS; `fil-robot` refuses the proxy's certificate with a
wrong CA bundle, and without one, with a message naming the bundle, while the right one gets through TLS
to the token check. And scaling out: the worker runs as ``--scale worker=N`` containers (default 2), every
one of them healthy and seen by Flower, and every labelling chunk of the published rounds was recorded by
one of them. On failure it shows each service's state and last log lines. Always ends with
`docker compose down -v`. Prints the time to the first published guide.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import requests

ROOT = Path(__file__).resolve().parents[1]
FIL_ROBOT = Path(sys.executable).parent / "fil-robot"
ROBOTS = ("robot-rgb", "robot-depth", "robot-segmentation")
SENSORS = {"rgb", "depth", "segmentation"}  # fil.names.SENSORS (a host-side script: tests/deploy checks the copy)
# small enough for a CI run on 2 cores, large enough for every step to be real: robots trained just enough
# that their last round is not degraded (400 frames and 3 epochs give models whose outputs vary by about
# 0.001, and every round collapses; 2,000 frames and 3 epochs 0.03 to 0.10); three uploads each
SMALL = {
    "FIL_ROBOT_FRAMES": "2000",
    "FIL_ROBOT_EPOCHS": "3",
    "FIL_ROBOT_EVERY": "1",
    "FIL_ROBOT_WAIT_GUIDE": "900",
    "FIL_ONLINE_EVERY": "3",
    "FIL_GUIDE_EPOCHS": "2",
    "FIL_SCENE_FRAMES": "150",
    "FIL_AUDIT_FRAMES": "40",
    "FIL_TORCH_THREADS": "1",
    # 750 scenes in chunks of 256: three labelling chunks a round, for the workers to share
    "FIL_LABEL_CHUNK_SCENES": "256",
}


def setting(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` for the compose file's environment, e.g. ``FIL_RGB_PRESET=fine96``."""
    key, sep, value = text.partition("=")
    if not sep or not key or not key.replace("_", "").isalnum() or not key.isupper():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with an upper-case KEY, got {text!r}")
    return key, value


def guide_presets(settings: dict[str, str]) -> dict[str, str]:
    """The guide preset a sensor's published guide must carry, for the sensors the settings name
    (``FIL_GUIDE_SENSOR_PRESETS``, ``sensor=preset`` pairs)."""
    pairs = (p.partition("=") for p in settings.get("FIL_GUIDE_SENSOR_PRESETS", "").split(",") if p)
    return {sensor: preset for sensor, _, preset in pairs}


def log(msg: str) -> None:
    print(f"[compose-test {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Compose:
    def __init__(self, files: list[Path], project: str, env_file: Path) -> None:
        self.base = ["docker-compose", "-p", project, "--env-file", str(env_file)]
        for f in files:
            self.base += ["-f", str(f)]
        self.docker = "/usr/bin/docker" if Path("/usr/bin/docker").exists() else "docker"

    def run(self, *args: str, timeout: float = 600, check: bool = True) -> str:
        res = subprocess.run(
            [*self.base, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
        )
        if check and res.returncode != 0:
            raise RuntimeError(f"docker-compose {' '.join(args)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
        return res.stdout

    def containers(self, service: str) -> list[str]:
        return sorted(self.run("ps", "-q", service, check=False).split())

    def container(self, service: str) -> str | None:
        ids = self.containers(service)
        return ids[0] if ids else None

    def inspect(self, service: str, cid: str | None = None) -> dict:
        cid = cid or self.container(service)
        if cid is None:
            return {}
        out = subprocess.run([self.docker, "inspect", cid], capture_output=True, text=True, check=True).stdout
        return json.loads(out)[0]

    def states(self, service: str) -> list[str]:
        """The state of each of a scaled service's containers."""
        return [self.state(service, cid) for cid in self.containers(service)]

    def state(self, service: str, cid: str | None = None) -> str:
        info = self.inspect(service, cid)
        if not info:
            return "not created"
        st = info["State"]
        health = st.get("Health", {}).get("Status")
        text = st["Status"] + (f" ({health})" if health else "")
        if st["Status"] == "exited":
            text += f" {st['ExitCode']}"
        if info.get("RestartCount"):
            text += f", {info['RestartCount']} restart(s)"
        return text

    def read_file(self, service: str, path: str) -> bytes:
        cid = self.container(service)
        res = subprocess.run([self.docker, "cp", f"{cid}:{path}", "-"], capture_output=True, check=True)
        with tarfile.open(fileobj=io.BytesIO(res.stdout)) as tar:
            member = tar.getmembers()[0]
            return tar.extractfile(member).read()  # type: ignore[union-attr]

    def services(self) -> list[str]:
        return self.run("config", "--services").split()

    def report(self) -> str:
        lines = []
        for s in self.services():
            lines.append(f"--- {s}: {self.state(s)}")
            lines.append(self.run("logs", "--no-color", "--tail", "25", s, check=False).rstrip())
        return "\n".join(lines)


class Failed(Exception):
    pass


class Https:
    """GETs verified against one CA bundle (given per request: a session's own is overridden by
    REQUESTS_CA_BUNDLE in the environment)."""

    ca: str | bool = True

    @classmethod
    def get(cls, url: str, **kw) -> requests.Response:
        return requests.get(url, verify=cls.ca, **kw)


def check(cond: bool, what: str) -> None:
    if not cond:
        raise Failed(what)
    log(f"ok: {what}")


def wait_for_fleet(c: Compose, url: str, auth: tuple[str, str], timeout: float, t_up: float) -> float:
    """Until every robot has exited 0; returns the seconds from `up` to the first published guide."""
    first_guide = None
    last_line = 0.0
    while True:
        now = time.time()
        if first_guide is None:
            try:
                rounds = Https.get(f"{url}/api/v1/rounds/", auth=auth, timeout=10).json()["results"]
                if any(r["state"] == "published" for r in rounds):
                    first_guide = now - t_up
                    log(f"first round published {first_guide:.0f} s after up")
            except (requests.RequestException, ValueError, KeyError):
                pass
        states = {r: c.state(r) for r in ROBOTS}
        for r, st in states.items():
            if "restart" in st or (st.startswith("exited") and not st.endswith(" 0")):
                raise Failed(f"{r} failed: {st}")
        if all(st == "exited 0" for st in states.values()):
            if first_guide is None:
                raise Failed("the robots finished but no round was ever seen published")
            return first_guide
        if now - t_up > timeout:
            raise Failed(f"the fleet did not finish in {timeout:.0f} s: {states}")
        if now - last_line > 30:
            cloud = {s: c.state(s) for s in ("web", "worker", "init", "flower")}
            log(f"{now - t_up:4.0f} s: " + ", ".join(f"{k} {v}" for k, v in {**cloud, **states}.items()))
            last_line = now
        time.sleep(5)


def check_fleet(
    c: Compose,
    url: str,
    flower: str,
    auth: tuple[str, str],
    flower_auth: tuple[str, str],
    presets: dict[str, str] | None = None,
    workers: int = 1,
) -> None:
    health = Https.get(f"{url}/api/v1/health/", timeout=10)
    check(
        health.status_code == 200 and health.json()["ok"] is True,
        f"health (database, broker, worker) is ok: {health.text[:200]}",
    )
    rounds = Https.get(f"{url}/api/v1/rounds/", auth=auth, timeout=10).json()["results"]
    published = [r for r in rounds if r["state"] == "published"]
    check(bool(published) and all(r["mode"] == "online" for r in rounds), f"{len(published)} online round(s) published")
    check({g["sensor"] for g in published[0]["guides"]} == SENSORS, "a published round has a guide for every sensor")
    for sensor, preset in sorted((presets or {}).items()):
        got = {g["preset"] for g in published[0]["guides"] if g["sensor"] == sensor}
        check(got == {preset}, f"the {sensor} guide has the preset the settings name, {preset} (got {sorted(got)})")
    degraded = [r["id"] for r in rounds if r["degraded"]]
    check(not published[0]["degraded"], f"its labels did not collapse (degraded rounds: {degraded or 'none'})")
    for sensor in sorted(SENSORS):
        g = Https.get(f"{url}/api/v1/guides/{sensor}/", auth=auth, timeout=10)
        w = Https.get(f"{url}/api/v1/guides/{sensor}/weights/", auth=auth, timeout=60)
        check(
            g.status_code == 200 and w.status_code == 200 and len(w.content) > 1000,
            f"the {sensor} guide and its weights are served ({len(w.content)} bytes)",
        )
    for r in ROBOTS:
        online = json.loads(c.read_file(r, "/robot/history/online.json"))
        kinds = [e["event"] for e in online["events"]]
        check(
            kinds.count("upload") >= 1 and "transfer" in kinds,
            f"{r} uploaded {kinds.count('upload')} time(s) and transferred",
        )
        check(len(c.read_file(r, "/robot/models/online.safetensors")) > 1000, f"{r} kept its transferred model")
    admin = Https.get(f"{url}/admin/login/", timeout=10)
    check(admin.status_code == 200 and "csrfmiddlewaretoken" in admin.text, "the admin login page is served")
    check(Https.get(flower, timeout=10).status_code == 401, "Flower refuses a request without credentials")
    seen = Https.get(f"{flower}/api/workers", params={"refresh": "1"}, auth=flower_auth, timeout=30)
    nodes = sorted(w for w in seen.json() if w.startswith("worker@")) if seen.status_code == 200 else []
    check(len(nodes) == workers, f"Flower, with its credentials, sees the {workers} worker(s): {nodes}")
    states = c.states("worker")
    check(
        len(states) == workers and all(s.startswith("running (healthy)") for s in states),
        f"each worker's own healthcheck: {states}",
    )
    # the rounds' labelling ran in chunks, each recorded by one of the running worker containers (which of
    # them takes a chunk is the broker's choice: the count is shown, not required)
    hosts: dict[str, int] = {}
    planned = 0
    for r in published:
        t = Https.get(f"{url}/api/v1/rounds/{r['id']}/", auth=auth, timeout=10).json()["stats"].get("timings", {})
        planned += int(t.get("chunks", 0))
        for host, n in (t.get("chunks_by") or {}).items():
            hosts[host] = hosts.get(host, 0) + n
    check(
        planned > 0 and sum(hosts.values()) == planned and set(hosts) <= set(nodes),
        f"the {len(published)} published round(s) were labelled in {planned} chunks, each by a running worker: "
        f"{hosts} ({len(hosts)} of {workers} worker(s) took some)",
    )


def _robot_guide(url: str, home: Path, *ca: str) -> subprocess.CompletedProcess:
    """`fil-robot ... guide` from the host against the proxy, with a token that is not one."""
    cmd = [str(FIL_ROBOT), "--home", str(home), "--sensor", "rgb", "--family", "town", "--server", url]
    cmd += ["--token", "not-a-token", *ca, "guide"]
    env = {k: v for k, v in os.environ.items() if k not in ("REQUESTS_CA_BUNDLE", "CURL_CA_BUNDLE")}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, check=False)


def check_tls(c: Compose, url: str, plain: str, https_port: int, ca: Path, tmp: Path) -> None:
    ports = c.inspect("web")["NetworkSettings"]["Ports"]
    check(not any(ports.values()), f"the web service publishes no port, only the proxy does: {ports}")
    api = requests.get(f"{plain}/api/v1/health/", timeout=10, allow_redirects=False)
    is_json = api.headers.get("Content-Type", "").startswith("application/json")
    code = api.json().get("error", {}).get("code") if is_json else None
    check(
        api.status_code == 403 and code == "https_required",
        f"plain HTTP to the API is refused: {api.status_code} {code}",
    )
    admin = requests.get(f"{plain}/admin/login/", timeout=10, allow_redirects=False)
    where = admin.headers.get("Location", "")
    check(
        admin.status_code == 301 and where == f"https://127.0.0.1:{https_port}/admin/login/",
        f"plain HTTP to the admin is redirected to HTTPS: {admin.status_code} {where}",
    )
    wrong = tmp / "wrong-ca.pem"
    subprocess.run(
        [
            *("openssl", "req", "-x509", "-new", "-nodes", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256"),
            *("-days", "1", "-subj", "/CN=not the cloud CA", "-keyout", str(tmp / "wrong.key"), "-out", str(wrong)),
        ],
        capture_output=True,
        check=True,
    )
    for what, flags, says in (
        ("a wrong CA bundle", ["--ca-bundle", str(wrong)], f"does not verify against the CA bundle {wrong}"),
        ("no CA bundle", [], "does not verify against the system's trust store"),
    ):
        res = _robot_guide(url, tmp / "robot", *flags)
        check(
            res.returncode == 1 and says in res.stderr and "certificate verify failed" in res.stderr,
            f"fil-robot with {what} refuses the proxy's certificate: exit {res.returncode}, "
            f"{res.stderr.strip()[-300:]}",
        )
    res = _robot_guide(url, tmp / "robot", "--ca-bundle", str(ca))
    check(
        res.returncode == 1 and "401" in res.stderr,
        f"fil-robot with the proxy's CA gets through TLS to the token check: {res.stderr.strip()[-200:]}",
    )


def _args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--override", action="append", default=[], help="a compose file on top of docker-compose.yml")
    ap.add_argument("--timeout", type=float, default=1800, help="seconds for the fleet to finish")
    ap.add_argument("--build-seconds", type=float, default=None, help="how long the images took (printed)")
    ap.add_argument("--workers", type=int, default=2, help="worker containers (`up --scale worker=N`; default 2)")
    ap.add_argument("--keep", action="store_true", help="leave the services up (for a look); down -v by hand")
    ap.add_argument(
        "--setting",
        type=setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting on top of the small ones, e.g. the full run's rgb: FIL_RGB_PRESET=fine96 "
        "FIL_GUIDE_SENSOR_PRESETS=rgb=fine96 FIL_FRAME_SIZES=rgb=96 (one --setting each)",
    )
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error("--workers takes at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _args(argv)

    https_port, http_port, flower_port = free_port(), free_port(), free_port()
    staff = ("operator", secrets.token_urlsafe(12))
    flower_auth = ("operator", secrets.token_urlsafe(12))
    settings = {
        "SECRET_KEY": secrets.token_urlsafe(50),
        "POSTGRES_PASSWORD": secrets.token_urlsafe(12),
        "FIL_STAFF_USER": staff[0],
        "FIL_STAFF_PASSWORD": staff[1],
        "FIL_FLOWER_USER": flower_auth[0],
        "FIL_FLOWER_PASSWORD": flower_auth[1],
        "FIL_HTTPS_PORT": str(https_port),
        "FIL_HTTP_PORT": str(http_port),
        "FIL_FLOWER_PORT": str(flower_port),
        **SMALL,
        **dict(args.setting),
    }
    if args.setting:
        log("settings: " + ", ".join(f"{k}={v}" for k, v in args.setting))
    tmp = Path(tempfile.mkdtemp(prefix="fil-compose-test."))
    env_file = tmp / "compose.env"
    env_file.write_text("".join(f"{k}={v}\n" for k, v in settings.items()))
    os.chmod(env_file, 0o600)
    project = f"filtest{secrets.token_hex(3)}"
    c = Compose([ROOT / "docker-compose.yml", *map(Path, args.override)], project, env_file)
    url, flower = f"https://127.0.0.1:{https_port}", f"https://127.0.0.1:{flower_port}"
    plain = f"http://127.0.0.1:{http_port}"
    ok = False
    t_up = time.time()
    try:
        scale = f"worker={args.workers}"
        log(f"docker-compose up -d --scale {scale} (project {project}; services: {', '.join(c.services())})")
        c.run("up", "-d", "--no-build", "--scale", scale, timeout=900)
        log(f"up returned after {time.time() - t_up:.0f} s (init done: scenes collected, robots registered)")
        ca = tmp / "ca.pem"
        ca.write_bytes(c.read_file("proxy", "/certs/ca.pem"))
        Https.ca = str(ca)
        log("the proxy's CA fetched from its certs volume; every request below is verified against it")
        first_guide = wait_for_fleet(c, url, staff, args.timeout, t_up)
        log(f"every robot finished {time.time() - t_up:.0f} s after up")
        check_fleet(c, url, flower, staff, flower_auth, guide_presets(settings), args.workers)
        check_tls(c, url, plain, https_port, ca, tmp)
        ok = True
        if args.build_seconds is not None:
            log(f"build {args.build_seconds:.0f} s")
        log(f"time to the first published guide: {first_guide:.0f} s after up; whole run {time.time() - t_up:.0f} s")
    except (Failed, RuntimeError, requests.RequestException, subprocess.TimeoutExpired) as e:
        log(f"FAILED: {e}")
        print(c.report(), flush=True)
    finally:
        if not args.keep:
            c.run("down", "-v", "--remove-orphans", timeout=300, check=False)
            log("down -v")
        env_file.unlink(missing_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
    log("passed" if ok else "failed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
