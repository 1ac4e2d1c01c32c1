"""Every environment variable the cloud (web and worker), the robots and the world read, in one table.

Each :class:`Var` has its type, default, bounds and description; :func:`read` is the one way a value
is read, and a bad one raises :class:`SettingError` naming the variable, what it is and what was given.
``.env.example`` and the docs' configuration page are written from this table by
``scripts/docs_pages.py``, and a test fails when either drifts. Standard library only: the web process,
the robots and the world import it without torch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fil.names import SENSORS

KINDS = ("str", "int", "float", "bool", "list", "pairs", "choice", "path", "url", "secret")
TRUE = frozenset({"1", "true", "yes", "on", "y"})
FALSE = frozenset({"0", "false", "no", "off", "n", ""})
SECTIONS = {
    "cloud": "The cloud server (web and worker)",
    "robot": "A robot (`fil-robot`; a flag given on the command line wins)",
    "world": "The world (`sim`)",
    "compose": "docker compose only (read by `docker-compose.yml`, not by the code)",
}


class SettingError(ValueError):
    """A variable's value that cannot be used; the message names the variable."""


@dataclass(frozen=True)
class Var:
    name: str
    kind: str
    default: Any
    what: str  # a short noun phrase, in errors: "NAME is <what> in [0, 1], not '2'"
    section: str = "cloud"
    minimum: float | None = None
    maximum: float | None = None
    below_maximum: bool = False  # the maximum itself is out of bounds
    choices: tuple[str, ...] = ()
    off: str | None = None  # the value that turns the feature off, if any
    example: str | None = None  # what .env.example shows, where not the default
    optional: bool = False  # commented out in .env.example: unset by default
    help: str = ""  # more, for .env.example and the docs

    def bounds(self) -> str:
        lo, hi = _num(self.minimum), _num(self.maximum)
        if self.minimum is not None and self.maximum is not None:
            text = f" in [{lo}, {hi}{')' if self.below_maximum else ']'}"
        elif self.minimum is not None:
            text = f", {lo} or more"
        elif self.maximum is not None:
            text = f", at most {hi}"
        else:
            text = ""
        return text + (f" ({self.off}: off)" if self.off is not None else "")

    def shown_default(self) -> str:
        if self.default is None:
            return ""
        if isinstance(self.default, bool):
            return "1" if self.default else "0"
        if isinstance(self.default, (list, tuple)):
            return ",".join(self.default)
        if isinstance(self.default, dict):
            return ",".join(f"{k}={v}" for k, v in self.default.items())
        return _num(self.default) if isinstance(self.default, float) else str(self.default)


def _num(x: float | None) -> str:
    if x is None:
        return ""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


def _parse(var: Var, text: str) -> Any:
    text = text.strip()
    kind = var.kind
    if kind == "bool":
        if text.lower() in TRUE:
            return True
        if text.lower() in FALSE:
            return False
        raise ValueError("a boolean (1 or 0)")
    if kind in ("int", "float"):
        try:
            value = int(text) if kind == "int" else float(text)
        except ValueError:
            raise ValueError("an integer" if kind == "int" else "a number") from None
        if not math.isfinite(value):
            raise ValueError("a finite number")
        return value
    if kind == "list":
        return [item.strip() for item in text.split(",") if item.strip()]
    if kind == "pairs":
        out = {}
        for item in (i.strip() for i in text.split(",")):
            if not item:
                continue
            key, sep, value = item.partition("=")
            if not sep or not key.strip() or not value.strip():
                raise ValueError(f"key=value pairs, comma-separated (got {item!r})")
            out[key.strip()] = value.strip()
        return out
    if kind == "choice" and text not in var.choices:
        raise ValueError(f"one of {', '.join(var.choices)}")
    return text


def _in_bounds(var: Var, value: Any) -> bool:
    if var.kind not in ("int", "float"):
        return True
    if var.minimum is not None and value < var.minimum:
        return False
    return var.maximum is None or (value < var.maximum if var.below_maximum else value <= var.maximum)


def read(name: str, source: Mapping[str, str] | None = None) -> Any:
    """The variable's value from the environment (or ``source``), typed and checked; its default when unset."""
    var = VARS[name]
    source = os.environ if source is None else source
    if name not in source:
        return var.default
    text = source[name]
    try:
        value = _parse(var, text)
    except ValueError as e:
        raise SettingError(f"{name} is {var.what}{var.bounds()}: {e}, not {text!r}") from None
    if not _in_bounds(var, value):
        raise SettingError(f"{name} is {var.what}{var.bounds()}, not {text.strip()!r}")
    return value


def _v(*args, **kw) -> Var:
    return Var(*args, **kw)


_SCREEN = "disagreement screening after fusion (fil.fusion.disagreement): "
_TABLE = (
    # ---- the cloud: Django
    _v(
        "DEBUG",
        "bool",
        True,
        "whether Django's debug mode is on (1 allows a built-in development secret; "
        "production, 0, refuses to start without SECRET_KEY)",
        example="0",
    ),
    _v(
        "SECRET_KEY",
        "secret",
        None,
        "Django's secret key (at least 50 random characters; required when DEBUG is 0)",
        example="change-me-to-at-least-50-random-characters-for-example-from-secrets-token-urlsafe",
    ),
    _v(
        "ALLOWED_HOSTS",
        "list",
        ["localhost", "127.0.0.1", "[::1]"],
        "the host names the server answers to",
        example="cloud.example.org,localhost",
    ),
    _v(
        "CSRF_TRUSTED_ORIGINS",
        "list",
        [],
        "origins trusted for the admin's forms behind a proxy",
        example="https://cloud.example.org",
    ),
    _v(
        "SECURE_SSL_REDIRECT",
        "bool",
        True,
        "whether plain HTTP is redirected to HTTPS (DEBUG 0 only; 0 only for a plain-HTTP lab network)",
    ),
    _v("SESSION_COOKIE_SECURE", "bool", True, "whether the session cookie is sent over HTTPS only (DEBUG 0 only)"),
    _v("CSRF_COOKIE_SECURE", "bool", True, "whether the CSRF cookie is sent over HTTPS only (DEBUG 0 only)"),
    _v(
        "SECURE_HSTS_SECONDS",
        "int",
        31536000,
        "how long browsers keep to HTTPS (HSTS, seconds; DEBUG 0 only)",
        minimum=0,
        optional=True,
    ),
    # ---- storage
    _v(
        "DATABASE_URL",
        "url",
        None,
        "the database (PostgreSQL in production; unset: SQLite under FIL_DATA_DIR)",
        example="postgres://fil:fil@127.0.0.1:5432/fil",
    ),
    _v(
        "CELERY_BROKER_URL",
        "url",
        "filesystem://",
        "the Celery broker (Redis in production; filesystem:// is the embedded default's, under FIL_DATA_DIR)",
        example="redis://127.0.0.1:6379/0",
    ),
    _v(
        "FIL_DATA_DIR",
        "path",
        None,
        "the cloud's files: uploads, labels, guides, scenes, the embedded "
        "default's database and broker (unset: var/ in the checkout)",
        example="/var/lib/fil",
    ),
    _v(
        "FIL_SCENE_DIR",
        "path",
        None,
        "the scene database (unset: FIL_DATA_DIR/scenes)",
        example="/var/lib/fil/scenes",
        optional=True,
    ),
    _v(
        "FIL_UPLOAD_MAX_BYTES",
        "int",
        32 * 1024 * 1024,
        "the largest upload in bytes (refused while it streams in)",
        minimum=1,
    ),
    _v("FIL_THROTTLE_UPLOADS", "str", "60/min", "each robot's upload rate limit (429 with Retry-After beyond it)"),
    _v("FIL_THROTTLE_ROUNDS", "str", "600/min", "each robot's rate limit of requests about rounds"),
    # ---- rounds
    _v("FIL_FUSION_RULE", "str", "median", "a round's default fusion rule (fil.fusion; a round may name its own)"),
    _v("FIL_FUSION_L2", "float", 1e-5, "the guides' L2 weight (the paper's lambda)", minimum=0),
    _v("FIL_GUIDE_EPOCHS", "int", 10, "a guide's training epochs", minimum=1),
    _v("FIL_GUIDE_PRESET", "str", "fast", "the guides' policy preset (fil.presets)"),
    _v(
        "FIL_GUIDE_SENSOR_PRESETS",
        "pairs",
        {},
        "sensor=preset pairs whose guide takes another preset than FIL_GUIDE_PRESET, e.g. rgb=fine",
    ),
    _v(
        "FIL_FRAME_SIZES",
        "pairs",
        {},
        "sensor=pixels pairs whose frames (scenes, uploads, guides) are not 64x64, "
        "e.g. rgb=96, with rgb=fine96 in FIL_GUIDE_SENSOR_PRESETS; recapture the scenes after a change",
    ),
    _v(
        "FIL_GUIDE_OBSTACLE_REPEAT",
        "int",
        4,
        "how many times a scene with an obstacle ahead enters each guide epoch (1: every scene once)",
        minimum=1,
    ),
    _v("FIL_GUIDE_SENSORS", "list", list(SENSORS), "the sensors a round trains guides for"),
    _v("FIL_ONLINE_EVERY", "int", 0, "f of the paper's Algorithm 1: a round after every f uploads", minimum=0, off="0"),
    _v(
        "FIL_DEGRADED_LABEL_STD",
        "float",
        0.02,
        "the fused labels' spread across scenes below which a round is "
        "degraded (no guides unless FIL_PUBLISH_DEGRADED)",
        minimum=0,
    ),
    _v(
        "FIL_DEGRADED_MODEL_STD",
        "float",
        0.02,
        "the spread of a private model's outputs below which it counts as near-constant (most near-constant: degraded)",
        minimum=0,
    ),
    _v(
        "FIL_PUBLISH_DEGRADED",
        "bool",
        False,
        "whether a degraded round's guides are trained and published (each "
        "says it is degraded; robots refuse it unless run with --accept-degraded)",
    ),
    _v(
        "FIL_FUSION_SCREEN",
        "choice",
        "exclude",
        _SCREEN + "off, flag (scores for staff) or exclude (fuse again without the flagged uploads)",
        choices=("off", "flag", "exclude"),
    ),
    _v(
        "FIL_FUSION_SCREEN_Z",
        "float",
        0.0,
        "a line in MADs",
        help="this round's disagreement; 3.5 is the usual line",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_FUSION_SCREEN_HISTORY_Z",
        "float",
        0.0,
        "a line in MADs",
        help="a robot's record over its last rounds; 2.0 is its line",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_FUSION_SCREEN_CORR",
        "float",
        0.0,
        "a correlation line",
        help="an upload whose outputs correlate with the fused labels below it is flagged: it steers against them",
        minimum=-1,
        maximum=1,
        off="-1",
    ),
    _v(
        "FIL_FUSION_SCREEN_MAJORITY",
        "bool",
        True,
        "whether an upload correlating negatively with most of the other uploads is flagged",
    ),
    _v(
        "FIL_FUSION_SCREEN_SPREAD",
        "float",
        0.05,
        "a share of the median upload's spread",
        help="an upload whose outputs vary less is flagged: it never learned",
        minimum=0,
        maximum=1,
        below_maximum=True,
        off="0",
    ),
    # ---- the worker
    _v(
        "FIL_TORCH_THREADS",
        "int",
        1,
        "torch threads per task (two tasks of two threads each spin against each other on two cores)",
        minimum=1,
    ),
    _v("FIL_LABEL_THREADS", "int", 2, "how many models a labelling task runs at once, one thread each", minimum=1),
    _v(
        "FIL_LABEL_CHUNK_SCENES",
        "int",
        1024,
        "scenes a labelling chunk (rounded up to a multiple of 256): a round with more is labelled in chunks "
        "that any worker takes, then merged; 0: every round in one task",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_LABEL_CHUNK_MODELS",
        "int",
        100,
        "models a labelling chunk: a round with more uploads is labelled in chunks of this many models on each "
        "range of scenes, so a chunk's memory does not grow with the fleet; 0: every model in each chunk",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_TASK_TIME_LIMIT",
        "int",
        7200,
        "a task's hard time limit in seconds (the soft limit is 60 s less)",
        minimum=61,
    ),
    _v(
        "FIL_ROUND_STALE_S",
        "int",
        600,
        "seconds without progress after which the workers' sweep re-sends a round",
        minimum=1,
    ),
    _v("FIL_ROUND_SWEEP_S", "int", 60, "how often each worker sweeps the rounds, in seconds", minimum=1),
    _v(
        "FIL_RETAIN_ROUNDS",
        "int",
        0,
        "keep the model files of the last N finished rounds' uploads (and of every robot's newest upload and "
        "every unfinished round's); the workers' sweep prunes older ones",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_RETAIN_GUIDES",
        "int",
        0,
        "keep the files of each sensor's newest N guides of finished rounds (and always the one served as "
        "the newest); the workers' sweep prunes older ones, whose rows stay and answer 410",
        minimum=0,
        off="0",
    ),
    _v(
        "FIL_WORKER_STALE_S",
        "int",
        30,
        "the worker heartbeat's age in seconds after which health says it is down",
        minimum=1,
    ),
    _v(
        "FIL_WORKER_CONSUME_S",
        "int",
        60,
        "seconds a worker may take no message (its own pings come every 10 s) "
        "while it runs nothing before health says it is down",
        minimum=1,
    ),
    _v("LOG_LEVEL", "choice", "INFO", "the log level", choices=("DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL")),
    _v(
        "FIL_LOG_FORMAT",
        "choice",
        "text",
        "the log lines' format: text (time, level, logger) or json (one object "
        "a line, for a log collector); the web, the worker and fil-robot alike",
        choices=("text", "json"),
    ),
    # ---- a robot
    _v("FIL_SERVER_URL", "url", None, "the cloud's base URL", section="robot", example="http://127.0.0.1:8000"),
    _v("FIL_TOKEN", "secret", None, "the robot's API token (manage.py create_robot prints it once)", section="robot"),
    _v(
        "FIL_TOKEN_FILE",
        "path",
        None,
        "a file holding the token, as a deployment's init step writes it",
        section="robot",
    ),
    _v(
        "FIL_CA_BUNDLE",
        "path",
        None,
        "PEM file of the CA(s) that signed the cloud's TLS certificate (unset: the system's trust store; "
        "the certificate is always verified)",
        section="robot",
        example="/certs/ca.pem",
    ),
    _v("FIL_SENSOR", "choice", None, "the robot's sensor", section="robot", choices=SENSORS),
    _v("FIL_FAMILY", "str", None, "the robot's private world: a named family or draw:<seed>", section="robot"),
    _v("FIL_ROBOT_HOME", "path", "robot", "the robot's folder (data, models, history, outbox)", section="robot"),
    _v("FIL_SEEDS", "list", ["1"], "the track seeds of its demonstrations", section="robot"),
    _v("FIL_FRAMES", "int", 3000, "demonstration frames per track seed", section="robot", minimum=1),
    _v("FIL_PRESET", "str", "fast", "the robot's policy preset (fil.presets)", section="robot"),
    _v("FIL_FAULT", "str", None, "a faulty robot's fault (fil.faults; robustness experiments)", section="robot"),
    _v(
        "FIL_ACCEPT_DEGRADED",
        "bool",
        False,
        "whether the robot moves onto a guide of a degraded round",
        section="robot",
    ),
    # ---- the world
    _v(
        "FIL_SIM_CACHE",
        "path",
        None,
        "where procedural textures are written once and reused (unset: the system temp folder)",
        section="world",
    ),
    # ---- docker compose
    _v("POSTGRES_PASSWORD", "secret", None, "the database's password", section="compose", example="change-me"),
    _v("FIL_STAFF_USER", "str", "operator", "the staff user init creates", section="compose"),
    _v("FIL_STAFF_PASSWORD", "secret", None, "its password", section="compose", example="change-me-too"),
    _v("FIL_STAFF_EMAIL", "str", "operator@localhost", "the staff user's e-mail", section="compose"),
    _v("FIL_FLOWER_USER", "str", "operator", "Flower's basic-auth user (the Celery monitor)", section="compose"),
    _v(
        "FIL_FLOWER_PASSWORD",
        "secret",
        None,
        "its password (there is no default)",
        section="compose",
        example="change-me-three",
    ),
    _v(
        "TORCH_INDEX_URL",
        "url",
        None,
        "the package index of PyTorch's CPU-only wheels (the image installs torch==2.13.0+cpu and nothing else)",
        section="compose",
        example="",
    ),
    _v(
        "FIL_BASE_IMAGE",
        "str",
        "python:3.11-slim",
        "the image's base: any Debian bookworm image (scripts/docker-local.sh makes one)",
        section="compose",
    ),
    _v(
        "FIL_PROXY_BASE_IMAGE",
        "str",
        "debian:bookworm-slim",
        "the TLS proxy image's base: any Debian bookworm image (nginx and openssl from its packages)",
        section="compose",
    ),
    _v("FIL_HTTPS_PORT", "int", 8443, "the proxy's HTTPS port on the host: the API and the admin", section="compose"),
    _v(
        "FIL_HTTP_PORT",
        "int",
        8080,
        "the proxy's plain-HTTP port on the host: API calls refused, the rest redirected to HTTPS",
        section="compose",
    ),
    _v(
        "FIL_TLS_HOSTS",
        "list",
        [],
        "names and addresses the proxy's own certificate covers besides proxy, localhost and 127.0.0.1",
        section="compose",
        example="cloud.example.org,10.0.0.5",
    ),
    _v("FIL_FLOWER_PORT", "int", 5555, "Flower's port on the host (over TLS, through the proxy)", section="compose"),
    _v("FIL_ROBOT_FRAMES", "int", 3000, "each robot's demonstration frames", section="compose"),
    _v("FIL_ROBOT_EPOCHS", "int", 12, "each robot's epochs", section="compose"),
    _v("FIL_ROBOT_EVERY", "int", 2, "each robot uploads every f epochs (Algorithm 1)", section="compose"),
    _v("FIL_ROBOT_WAIT_GUIDE", "int", 900, "seconds a robot waits at the end for a first guide", section="compose"),
    _v("FIL_SCENE_FRAMES", "int", 1000, "the cloud's scenes a family", section="compose"),
    _v(
        "FIL_AUDIT_FRAMES",
        "int",
        200,
        "the expert-labelled audit scenes a family (they only measure)",
        section="compose",
    ),
    _v(
        "FIL_RGB_PRESET",
        "str",
        "fast",
        "the rgb robot's preset (the full run's: fine96, with "
        "rgb=fine96 in FIL_GUIDE_SENSOR_PRESETS and rgb=96 in FIL_FRAME_SIZES)",
        section="compose",
    ),
    _v("FIL_DEPTH_PRESET", "str", "fast", "the depth robot's preset", section="compose"),
    _v("FIL_SEGMENTATION_PRESET", "str", "fast", "the segmentation robot's preset", section="compose"),
)
VARS: dict[str, Var] = {v.name: v for v in _TABLE}
assert len(VARS) == len(_TABLE), "a variable is listed twice"
assert all(v.kind in KINDS and v.section in SECTIONS for v in _TABLE)


def check_all(section: str, source: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Every variable of a section read at once: the first bad one raises, naming it."""
    return {name: read(name, source) for name, var in VARS.items() if var.section == section}
