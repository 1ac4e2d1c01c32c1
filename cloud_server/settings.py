"""Settings of the FIL Cloud server, read from the environment (see ``.env.example``).

The embedded default needs no server installed: SQLite (WAL, busy timeout) and files under
``FIL_DATA_DIR``, and Celery over kombu's filesystem transport with a real worker process. Production
sets ``DATABASE_URL`` (PostgreSQL) and ``CELERY_BROKER_URL`` (Redis); the code is the same.
"""

from __future__ import annotations

from pathlib import Path

import environ
from django.core.exceptions import ImproperlyConfigured

from fil import envvars
from fil.presets import frame_sizes, presets_of_size

BASE_DIR = Path(__file__).resolve().parent.parent
env = environ.Env()
if (BASE_DIR / ".env").is_file():
    env.read_env(BASE_DIR / ".env")


# every cloud variable of the one table (fil.envvars: type, default, bounds) read once, here: the first bad
# one stops start-up, named
try:
    _CLOUD = envvars.check_all("cloud")
except envvars.SettingError as e:
    raise ImproperlyConfigured(str(e)) from None


def setting(name: str):
    """A cloud variable's value, as read and checked at start-up."""
    return _CLOUD[name]


DATA_DIR = Path(setting("FIL_DATA_DIR") or BASE_DIR / "var")
DEBUG = setting("DEBUG")
SECRET_KEY = setting("SECRET_KEY") or ("insecure-development-key-only-for-debug" if DEBUG else "")
if not SECRET_KEY:
    raise ImproperlyConfigured("SECRET_KEY must be set when DEBUG is off")
ALLOWED_HOSTS = setting("ALLOWED_HOSTS")
CSRF_TRUSTED_ORIGINS = setting("CSRF_TRUSTED_ORIGINS")

INSTALLED_APPS = [
    "django.contrib.admin",
    "django.contrib.auth",
    "django.contrib.contenttypes",
    "django.contrib.sessions",
    "django.contrib.messages",
    "django.contrib.staticfiles",
    "rest_framework",
    "drf_spectacular",
    "drf_spectacular_sidecar",
    "cloud_server.robots",
    "cloud_server.federation",
    "cloud_server.guides",
]
MIDDLEWARE = [
    "django.middleware.security.SecurityMiddleware",
    "whitenoise.middleware.WhiteNoiseMiddleware",  # the admin's and the API docs' static files, from gunicorn
    "django.contrib.sessions.middleware.SessionMiddleware",
    "django.middleware.common.CommonMiddleware",
    "django.middleware.csrf.CsrfViewMiddleware",
    "django.contrib.auth.middleware.AuthenticationMiddleware",
    "django.contrib.messages.middleware.MessageMiddleware",
    "django.middleware.clickjacking.XFrameOptionsMiddleware",
]
ROOT_URLCONF = "cloud_server.urls"
TEMPLATES = [
    {
        "BACKEND": "django.template.backends.django.DjangoTemplates",
        "DIRS": [],
        "APP_DIRS": True,
        "OPTIONS": {
            "context_processors": [
                "django.template.context_processors.request",
                "django.contrib.auth.context_processors.auth",
                "django.contrib.messages.context_processors.messages",
            ]
        },
    }
]
WSGI_APPLICATION = "cloud_server.wsgi.application"

DATABASES = {"default": env.db("DATABASE_URL", default=f"sqlite:///{DATA_DIR / 'db.sqlite3'}")}
if DATABASES["default"]["ENGINE"] == "django.db.backends.sqlite3":
    DATABASES["default"]["OPTIONS"] = {
        "init_command": "PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL;",
        "timeout": 30,  # seconds a writer waits for the lock (the busy timeout)
        "transaction_mode": "IMMEDIATE",  # take the write lock at BEGIN: no upgrade deadlocks
    }
else:
    DATABASES["default"].setdefault("CONN_MAX_AGE", 60)
    # a persistent connection is checked before it is reused: after the database restarts, no request
    # meets the dead connection (measured: without this, the first request of each web worker got a 503)
    DATABASES["default"].setdefault("CONN_HEALTH_CHECKS", True)
DEFAULT_AUTO_FIELD = "django.db.models.BigAutoField"
USE_TZ = True
TIME_ZONE = "UTC"
STATIC_URL = "static/"
STATIC_ROOT = DATA_DIR / "static"
STATIC_ROOT.mkdir(parents=True, exist_ok=True)
WHITENOISE_USE_FINDERS = True  # serve straight from the apps when collectstatic has not run (embedded default)
STORAGES = {
    "default": {"BACKEND": "django.core.files.storage.FileSystemStorage"},
    "staticfiles": {"BACKEND": "django.contrib.staticfiles.storage.StaticFilesStorage"},
}
MEDIA_ROOT = DATA_DIR / "media"

# ---- uploads: a model is a few hundred kB to a few MB; anything larger is refused while it streams in
FIL_UPLOAD_MAX_BYTES = setting("FIL_UPLOAD_MAX_BYTES")
FILE_UPLOAD_HANDLERS = ["cloud_server.federation.upload_limit.LimitedUploadHandler"]
FILE_UPLOAD_MAX_MEMORY_SIZE = FIL_UPLOAD_MAX_BYTES + 1  # handled in memory by the limited handler
DATA_UPLOAD_MAX_MEMORY_SIZE = 1024 * 1024  # the non-file fields of a request

# ---- federation defaults (a round may override rule, l2, epochs, preset, sensors)
FIL_SCENE_DIR = Path(setting("FIL_SCENE_DIR") or DATA_DIR / "scenes")
FIL_FUSION_RULE = setting("FIL_FUSION_RULE")
FIL_FUSION_L2 = setting("FIL_FUSION_L2")
FIL_GUIDE_EPOCHS = setting("FIL_GUIDE_EPOCHS")
FIL_GUIDE_PRESET = setting("FIL_GUIDE_PRESET")
# sensor=preset pairs (e.g. "rgb=fine"): a sensor whose guide takes another preset than FIL_GUIDE_PRESET.
# The experiment's full run gives rgb `fine` (its robots and guide); a robot fine-tunes whatever preset its
# guide has, so rgb robots that trained `fast` move onto a `fine` policy with their first transfer
FIL_GUIDE_SENSOR_PRESETS = setting("FIL_GUIDE_SENSOR_PRESETS")
# a scene whose own segmentation capture shows an obstacle on the road ahead enters each epoch of a guide's
# training this many times (fil.guide.obstacle_repeats; 1: every scene once). The guides' study chose 4 on
# the validation family (reports/guides): obstacles are the guides' failures, and one scene in ten
FIL_GUIDE_OBSTACLE_REPEAT = setting("FIL_GUIDE_OBSTACLE_REPEAT")
FIL_GUIDE_SENSORS = setting("FIL_GUIDE_SENSORS")
# sensor=pixels pairs (e.g. "rgb=96"): a sensor whose square frames are not the cameras' default 64. The
# scene database captures that sensor at that size (collect_scenes), so the cloud takes for it only uploads
# and guides of a preset of that input size (fine96 for 96: the imitation study's choice for rgb,
# reports/imitation-size); each guide's preset must fit its sensor's size, checked here
try:
    FIL_FRAME_SIZES = frame_sizes(setting("FIL_FRAME_SIZES"))
except ValueError as e:
    raise ImproperlyConfigured(f"FIL_FRAME_SIZES: {e}") from None
for _sensor in FIL_GUIDE_SENSORS:
    _preset = FIL_GUIDE_SENSOR_PRESETS.get(_sensor, FIL_GUIDE_PRESET)
    _px, _want = FIL_FRAME_SIZES.get(_sensor), presets_of_size(FIL_FRAME_SIZES.get(_sensor, 0))
    if _px is not None and _preset not in _want:
        raise ImproperlyConfigured(
            f"{_sensor}'s guide preset {_preset!r} does not take {_sensor}'s {_px}x{_px} frames (FIL_FRAME_SIZES): "
            f"set FIL_GUIDE_SENSOR_PRESETS={_sensor}=one of {', '.join(_want)}"
        )
# a round whose fused labels have collapsed (fil.fusion.collapse: label spread across scenes, or most
# private models near-constant, below these) is marked degraded; its guides are trained and published only
# with FIL_PUBLISH_DEGRADED, and then every robot is told (the guide says degraded, with the reason)
FIL_DEGRADED_LABEL_STD = setting("FIL_DEGRADED_LABEL_STD")
FIL_DEGRADED_MODEL_STD = setting("FIL_DEGRADED_MODEL_STD")
FIL_PUBLISH_DEGRADED = setting("FIL_PUBLISH_DEGRADED")
# disagreement screening (fil.fusion.disagreement): each upload's outputs against the fused labels and
# the other uploads (their direction and spread; and, when their lines are set, the size of its
# disagreement in median absolute deviations this round, FIL_FUSION_SCREEN_Z, and over its robot's recent
# rounds, FIL_FUSION_SCREEN_HISTORY_Z); off, flag (recorded for staff), or exclude (fuse again without the
# flagged, the default: measured, the labels it keeps are as good in clean fleets and better with faulty
# robots than flag's, fil-experiment screening)
FIL_FUSION_SCREEN = setting("FIL_FUSION_SCREEN")
# the one-round line is off by default (0): measured, it only left out honest models far from home once the
# direction and spread tests were in place (fil.fusion.disagreement); 3.5 is the usual line when it is wanted
FIL_FUSION_SCREEN_Z = setting("FIL_FUSION_SCREEN_Z")
# the record's line is off by default (0) too: measured over eight rounds, what it alone caught labels no
# worse kept, and it left out honest robots far from home; 2.0 is its line when it is wanted
FIL_FUSION_SCREEN_HISTORY_Z = setting("FIL_FUSION_SCREEN_HISTORY_Z")
# an upload whose outputs correlate with the round's fused labels below this is flagged too (a model
# that steers against the fleet: fil.fusion.disagreement.Agreement)
FIL_FUSION_SCREEN_CORR = setting("FIL_FUSION_SCREEN_CORR")
# an upload whose outputs correlate negatively with most of the other uploads is flagged too, while those so
# opposed are a minority of the round (fil.fusion.disagreement.against_majority)
FIL_FUSION_SCREEN_MAJORITY = setting("FIL_FUSION_SCREEN_MAJORITY")
# an upload whose outputs vary less than this share of the round's median upload's is flagged too (a policy
# that never learned: fil.fusion.disagreement.quiet_uploads); 0: off
FIL_FUSION_SCREEN_SPREAD = setting("FIL_FUSION_SCREEN_SPREAD")
# a pending or running round that has not advanced for this long is re-sent by the workers' sweep (its
# labelling and guide training report progress every batch and epoch, far more often than this)
FIL_ROUND_STALE_S = setting("FIL_ROUND_STALE_S")
FIL_ROUND_SWEEP_S = setting("FIL_ROUND_SWEEP_S")  # how often each worker sweeps the rounds
FIL_RETAIN_ROUNDS = setting("FIL_RETAIN_ROUNDS")  # 0: every upload's file is kept (federation.retention)
FIL_RETAIN_GUIDES = setting("FIL_RETAIN_GUIDES")  # 0: every guide's file is kept (federation.retention)
FIL_ONLINE_EVERY = setting("FIL_ONLINE_EVERY")  # f of Algorithm 1: a round after every f uploads; 0: off
# torch threads per task. 1: the worker runs two tasks at once (a round's guides train in parallel), and
# two tasks of two threads each on two cores are far slower than of one (guides 34 s against 7 s in the
# fleet benchmark: the threads spin against each other)
FIL_TORCH_THREADS = setting("FIL_TORCH_THREADS")
# models a labelling task runs at once, each in its own thread: labelling is the one step of a round with
# nothing of it beside it, so it may use the worker's second core (1.97x with two threads)
FIL_LABEL_THREADS = setting("FIL_LABEL_THREADS")
# a round with more scenes is labelled in chunks of this many that any worker takes (federation.labelling)
FIL_LABEL_CHUNK_SCENES = setting("FIL_LABEL_CHUNK_SCENES")
FIL_LABEL_CHUNK_MODELS = setting("FIL_LABEL_CHUNK_MODELS")
# a worker that took no message (its own pings, every 10 s) for this long and runs nothing is down
FIL_WORKER_CONSUME_S = setting("FIL_WORKER_CONSUME_S")
FIL_WORKER_STALE_S = setting("FIL_WORKER_STALE_S")  # a worker heartbeat older than this is down

# ---- Celery: a broker server in production, the filesystem on the embedded default
CELERY_BROKER_URL = setting("CELERY_BROKER_URL")
if CELERY_BROKER_URL.startswith("filesystem://"):
    _queue = DATA_DIR / "broker" / "queue"
    for _d in (_queue, DATA_DIR / "broker" / "processed", DATA_DIR / "broker" / "control"):
        _d.mkdir(parents=True, exist_ok=True)  # kombu expects its folders to exist
    # kombu's own filesystem transport can hand the worker a half-written message (cloud_server.broker)
    CELERY_BROKER_TRANSPORT = "cloud_server.broker:Transport"
    CELERY_BROKER_TRANSPORT_OPTIONS = {
        "data_folder_in": str(_queue),
        "data_folder_out": str(_queue),
        "processed_folder": str(DATA_DIR / "broker" / "processed"),
        "control_folder": str(DATA_DIR / "broker" / "control"),  # else kombu writes ./control in the cwd
        "store_processed": False,
        "polling_interval": 0.5,
    }
else:
    # kept above the task time limit, so that Redis never hands a task that is still running to a second
    # worker; recovery from a dead worker does not wait for it: the workers' round sweep re-sends a round
    # that stopped advancing (FIL_ROUND_STALE_S), and a late duplicate of a finished step does nothing
    CELERY_BROKER_TRANSPORT_OPTIONS = {"visibility_timeout": 3 * 3600}
if CELERY_BROKER_URL.startswith(("redis://", "rediss://")):  # rate-limit counters shared by every web worker
    CACHES = {"default": {"BACKEND": "django.core.cache.backends.redis.RedisCache", "LOCATION": CELERY_BROKER_URL}}
CELERY_TASK_IGNORE_RESULT = True  # tasks report through the database, never through results
CELERY_TASK_ACKS_LATE = True
CELERY_TASK_REJECT_ON_WORKER_LOST = True
CELERY_WORKER_PREFETCH_MULTIPLIER = 1
CELERY_TASK_TIME_LIMIT = setting("FIL_TASK_TIME_LIMIT")
CELERY_TASK_SOFT_TIME_LIMIT = CELERY_TASK_TIME_LIMIT - 60
CELERY_BROKER_CONNECTION_RETRY_ON_STARTUP = True

# ---- REST API
REST_FRAMEWORK = {
    "DEFAULT_AUTHENTICATION_CLASSES": [
        "cloud_server.robots.auth.RobotTokenAuthentication",
        "cloud_server.api.staff_auth.StaffTokenAuthentication",  # Basic's password check, once (its docstring)
        "rest_framework.authentication.SessionAuthentication",
        "rest_framework.authentication.BasicAuthentication",
    ],
    "DEFAULT_PERMISSION_CLASSES": ["rest_framework.permissions.IsAuthenticated"],
    "DEFAULT_SCHEMA_CLASS": "drf_spectacular.openapi.AutoSchema",
    "EXCEPTION_HANDLER": "cloud_server.api.errors.exception_handler",
    "DEFAULT_PAGINATION_CLASS": "cloud_server.api.pagination.BoundedLimitOffsetPagination",
    "PAGE_SIZE": 50,
    "UNAUTHENTICATED_USER": None,
}
# per robot; see cloud_server/api/throttling.py
FIL_THROTTLE_RATES = {
    "uploads": setting("FIL_THROTTLE_UPLOADS"),
    "rounds": setting("FIL_THROTTLE_ROUNDS"),
}
SPECTACULAR_SETTINGS = {
    "TITLE": "FIL Cloud API",
    "DESCRIPTION": "Federated imitation learning: robots upload policy parameters (never data), the cloud "
    "fuses them into guide models per sensor type and serves them.",
    "VERSION": "1",
    "SERVE_INCLUDE_SCHEMA": False,
    "SWAGGER_UI_DIST": "SIDECAR",
    "SWAGGER_UI_FAVICON_HREF": "SIDECAR",
    "REDOC_DIST": "SIDECAR",
    "COMPONENT_SPLIT_REQUEST": True,
    "ENUM_NAME_OVERRIDES": {"SensorEnum": "cloud_server.robots.models.SENSOR_CHOICES"},
}


# time, level and logger on every line (fil.logs); FIL_LOG_FORMAT=json: one JSON object a line, for containers
LOGGING = {
    "version": 1,
    "disable_existing_loggers": False,
    "formatters": {"fil": {"()": "fil.logs.formatter", "fmt": setting("FIL_LOG_FORMAT")}},
    "handlers": {"console": {"class": "logging.StreamHandler", "formatter": "fil"}},
    "root": {"handlers": ["console"], "level": setting("LOG_LEVEL")},
}

# ---- production hardening (DEBUG off): `manage.py check --deploy` passes without warnings
if not DEBUG:
    SECURE_SSL_REDIRECT = setting("SECURE_SSL_REDIRECT")
    SECURE_PROXY_SSL_HEADER = ("HTTP_X_FORWARDED_PROTO", "https")
    SECURE_HSTS_SECONDS = setting("SECURE_HSTS_SECONDS")
    SECURE_HSTS_INCLUDE_SUBDOMAINS = True
    SECURE_HSTS_PRELOAD = True
    SESSION_COOKIE_SECURE = setting("SESSION_COOKIE_SECURE")
    CSRF_COOKIE_SECURE = setting("CSRF_COOKIE_SECURE")
    SECURE_CONTENT_TYPE_NOSNIFF = True
    X_FRAME_OPTIONS = "DENY"
