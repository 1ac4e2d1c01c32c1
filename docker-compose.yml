# FIL Cloud: the cloud (PostgreSQL, Redis, web, worker, init, flower, and the TLS proxy in front of web and
# flower) and one robot per sensor type.
#
#   cp .env.example .env   # set SECRET_KEY, FIL_STAFF_PASSWORD, FIL_FLOWER_PASSWORD, POSTGRES_PASSWORD and
#                          # TORCH_INDEX_URL (the package index of PyTorch's CPU-only wheels)
#   docker compose build
#   docker compose up      # the cloud, then three robots running online FIL (Algorithm 1)
#
# Machines that cannot pull public images: scripts/docker-local.sh builds the images from Debian's packages
# and adds docker-compose.local.yml (make compose-test runs this whole file that way and checks it).
#
# More robots: copy a robot-* service with its own FIL_ROBOT_NAME (and add the name to init's --robots),
# or `docker compose up --scale robot-rgb=1` per sensor; each robot keeps its data in its own volume.
# The init service registers the robots and writes each token to the shared `tokens` volume, where the
# robot reads it (FIL_TOKEN_FILE): no secret is copied by hand.
#
# HTTPS end to end: only the proxy publishes ports (HTTPS on FIL_HTTPS_PORT, 8443 by default; Flower on
# FIL_FLOWER_PORT over TLS; plain HTTP on FIL_HTTP_PORT, which refuses API calls and redirects the rest).
# On its first start it makes a private CA and a certificate for proxy, localhost, 127.0.0.1 and
# FIL_TLS_HOSTS, kept in the `certs` volume; the robots verify against its ca.pem (FIL_CA_BUNDLE). To serve
# your own certificate, put server.pem, server.key and ca.pem in that volume before `up`. From the host:
#   docker compose cp proxy:/certs/ca.pem .  &&  curl --cacert ca.pem https://localhost:8443/api/v1/health/

x-fil-env: &fil-env
  DEBUG: "0"
  SECRET_KEY: ${SECRET_KEY:?set SECRET_KEY in .env}
  ALLOWED_HOSTS: ${ALLOWED_HOSTS:-localhost,127.0.0.1,web,proxy}
  DATABASE_URL: postgres://fil:${POSTGRES_PASSWORD:-fil}@db:5432/fil
  CELERY_BROKER_URL: redis://redis:6379/0
  FIL_DATA_DIR: /var/lib/fil
  # TLS ends at the proxy, which sets X-Forwarded-Proto (Django's SECURE_PROXY_SSL_HEADER); the web service
  # is reachable only through it, so Django redirects anything that did not come over HTTPS and sends its
  # cookies over HTTPS only. HSTS stays off by default: a private CA's certificate is not a public name's
  SECURE_SSL_REDIRECT: ${SECURE_SSL_REDIRECT:-1}
  SESSION_COOKIE_SECURE: ${SESSION_COOKIE_SECURE:-1}
  CSRF_COOKIE_SECURE: ${CSRF_COOKIE_SECURE:-1}
  SECURE_HSTS_SECONDS: ${SECURE_HSTS_SECONDS:-0}
  FIL_ONLINE_EVERY: ${FIL_ONLINE_EVERY:-3}
  FIL_GUIDE_EPOCHS: ${FIL_GUIDE_EPOCHS:-8}
  FIL_GUIDE_OBSTACLE_REPEAT: ${FIL_GUIDE_OBSTACLE_REPEAT:-4}
  FIL_GUIDE_SENSOR_PRESETS: ${FIL_GUIDE_SENSOR_PRESETS:-}
  FIL_FRAME_SIZES: ${FIL_FRAME_SIZES:-}
  FIL_TORCH_THREADS: ${FIL_TORCH_THREADS:-1}
  FIL_LABEL_THREADS: ${FIL_LABEL_THREADS:-2}
  FIL_LABEL_CHUNK_SCENES: ${FIL_LABEL_CHUNK_SCENES:-1024}
  FIL_LABEL_CHUNK_MODELS: ${FIL_LABEL_CHUNK_MODELS:-100}
  FIL_LOG_FORMAT: ${FIL_LOG_FORMAT:-text}
  MPLBACKEND: Agg

x-build: &build
  context: .
  args:
    BASE_IMAGE: ${FIL_BASE_IMAGE:-python:3.11-slim}
    TORCH_INDEX_URL: ${TORCH_INDEX_URL:-}

x-robot: &robot
  build: *build
  image: fil-cloud
  command: ["fil-robot", "--epochs", "${FIL_ROBOT_EPOCHS:-12}", "run", "--mode", "online",
            "--every", "${FIL_ROBOT_EVERY:-2}", "--wait-guide", "${FIL_ROBOT_WAIT_GUIDE:-900}"]
  depends_on:
    init:
      condition: service_completed_successfully
    proxy:
      condition: service_healthy
  restart: on-failure

services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: fil
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-fil}
      POSTGRES_DB: fil
    volumes: ["db-data:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fil -d fil"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  web:
    build: *build
    image: fil-cloud
    command: ["sh", "-c", "python manage.py migrate --noinput && exec gunicorn cloud_server.wsgi --bind 0.0.0.0:8000 --workers 2 --timeout 300"]
    environment: *fil-env
    expose: ["8000"]  # inside the compose network only: the proxy is the way in
    volumes: ["fil-data:/var/lib/fil"]
    depends_on:
      db: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      # from inside the container, as the proxy would forward it (the header marks it HTTPS, so Django's
      # redirect does not answer instead of the health endpoint)
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen(u.Request('http://127.0.0.1:8000/api/v1/health/?scope=web', headers={'X-Forwarded-Proto': 'https'}), timeout=5)"]
      interval: 10s
      timeout: 8s
      retries: 30

  worker:
    image: fil-cloud
    command: ["celery", "-A", "cloud_server", "worker", "--hostname", "worker@%h", "--loglevel", "INFO",
              "--concurrency", "2"]
    environment: *fil-env
    volumes: ["fil-data:/var/lib/fil"]
    depends_on:
      web: {condition: service_healthy}
    # this worker answers a ping over the broker (not the web service, not another worker); the broker's
    # URL alone, not the app: loading Django and the tasks (torch) took 16 s of a loaded machine's 25
    healthcheck:
      test: ["CMD-SHELL", "celery -b \"$$CELERY_BROKER_URL\" inspect ping --timeout 10 -d worker@$$HOSTNAME"]
      interval: 30s
      timeout: 25s
      retries: 5
      start_period: 30s

  init:
    image: fil-cloud
    command: ["python", "manage.py", "init_cloud", "--robots", "rgb-1:rgb,depth-1:depth,segmentation-1:segmentation",
              "--token-dir", "/tokens", "--scene-frames", "${FIL_SCENE_FRAMES:-1000}",
              "--audit-frames", "${FIL_AUDIT_FRAMES:-200}"]
    environment:
      <<: *fil-env
      DJANGO_SUPERUSER_USERNAME: ${FIL_STAFF_USER:-operator}
      DJANGO_SUPERUSER_PASSWORD: ${FIL_STAFF_PASSWORD:?set FIL_STAFF_PASSWORD in .env}
      DJANGO_SUPERUSER_EMAIL: ${FIL_STAFF_EMAIL:-operator@localhost}
    volumes: ["fil-data:/var/lib/fil", "tokens:/tokens"]
    depends_on:
      web: {condition: service_healthy}
    restart: "no"

  flower:
    image: fil-cloud
    command: ["celery", "-A", "cloud_server", "flower", "--port=5555"]
    environment:
      <<: *fil-env
      FLOWER_BASIC_AUTH: ${FIL_FLOWER_USER:-operator}:${FIL_FLOWER_PASSWORD:?set FIL_FLOWER_PASSWORD in .env}
    expose: ["5555"]  # through the proxy, over TLS
    depends_on:
      redis: {condition: service_healthy}

  proxy:
    build:
      context: docker/proxy
      args:
        BASE_IMAGE: ${FIL_PROXY_BASE_IMAGE:-debian:bookworm-slim}
    image: fil-proxy
    environment:
      FIL_HTTPS_PORT: ${FIL_HTTPS_PORT:-8443}
      FIL_TLS_HOSTS: ${FIL_TLS_HOSTS:-}
    ports: ["${FIL_HTTPS_PORT:-8443}:443", "${FIL_HTTP_PORT:-8080}:80", "${FIL_FLOWER_PORT:-5555}:5555"]
    volumes: ["certs:/certs"]
    depends_on:
      web: {condition: service_healthy}
    healthcheck:  # nginx up, and the CA the robots verify against written
      test: ["CMD-SHELL", "test -s /certs/ca.pem && kill -0 $$(cat /run/nginx.pid)"]
      interval: 5s
      timeout: 3s
      retries: 30

  robot-rgb:
    <<: *robot
    environment: {FIL_SERVER_URL: "https://proxy", FIL_CA_BUNDLE: /certs/ca.pem, FIL_TOKEN_FILE: /tokens/rgb-1.token, FIL_SENSOR: rgb,
                  FIL_FAMILY: town, FIL_ROBOT_HOME: /robot, FIL_FRAMES: "${FIL_ROBOT_FRAMES:-3000}", MPLBACKEND: Agg,
                  FIL_PRESET: "${FIL_RGB_PRESET:-fast}"}
    volumes: ["tokens:/tokens:ro", "certs:/certs:ro", "robot-rgb:/robot"]

  robot-depth:
    <<: *robot
    environment: {FIL_SERVER_URL: "https://proxy", FIL_CA_BUNDLE: /certs/ca.pem, FIL_TOKEN_FILE: /tokens/depth-1.token, FIL_SENSOR: depth,
                  FIL_FAMILY: rural, FIL_ROBOT_HOME: /robot, FIL_FRAMES: "${FIL_ROBOT_FRAMES:-3000}", MPLBACKEND: Agg,
                  FIL_PRESET: "${FIL_DEPTH_PRESET:-fast}"}
    volumes: ["tokens:/tokens:ro", "certs:/certs:ro", "robot-depth:/robot"]

  robot-segmentation:
    <<: *robot
    environment: {FIL_SERVER_URL: "https://proxy", FIL_CA_BUNDLE: /certs/ca.pem, FIL_TOKEN_FILE: /tokens/segmentation-1.token,
                  FIL_SENSOR: segmentation, FIL_FAMILY: highway, FIL_ROBOT_HOME: /robot,
                  FIL_FRAMES: "${FIL_ROBOT_FRAMES:-3000}", MPLBACKEND: Agg,
                  FIL_PRESET: "${FIL_SEGMENTATION_PRESET:-fast}"}
    volumes: ["tokens:/tokens:ro", "certs:/certs:ro", "robot-segmentation:/robot"]

volumes:
  db-data:
  fil-data:
  tokens:
  certs:
  robot-rgb:
  robot-depth:
  robot-segmentation:
