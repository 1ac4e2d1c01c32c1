# One image for every FIL service: web (gunicorn), worker and flower (celery), init, and the robots.
#
# torch is the CPU build, always (torch==2.13.0+cpu: a CUDA build of several GB is never taken). PyPI has
# no CPU build, so name the package index of PyTorch's CPU-only wheels (the one PyTorch's install page gives
# for pip, CPU), in .env or on the command line:
#   docker compose build --build-arg TORCH_INDEX_URL=<that index>
# Without it the build stops at the torch step with pip's "No matching distribution found".
#
# BASE_IMAGE: python:3.11-slim by default; any Debian bookworm image works (python3 and python3-venv are
# installed from Debian's packages when missing): scripts/docker-local.sh builds such a base itself for
# machines that cannot pull public images. The project lives in a virtual environment, /opt/venv.
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE}
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 MPLBACKEND=Agg \
    VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH
WORKDIR /app
RUN if ! python3 -c 'import ensurepip, venv' 2>/dev/null; then \
        apt-get update && apt-get install -y --no-install-recommends python3 python3-venv ca-certificates \
        && rm -rf /var/lib/apt/lists/*; \
    fi \
    && python3 -m venv /opt/venv \
    && useradd --create-home --uid 1000 fil
COPY docker/pip-install.sh /usr/local/bin/fil-pip-install
ARG TORCH_INDEX_URL=""
ARG BUILD_CA_URL=""
ARG BUILD_FIND_LINKS=""
RUN fil-pip-install "torch==2.13.0+cpu"
COPY pyproject.toml README.md manage.py ./
COPY sim sim
COPY fil fil
COPY robot_client robot_client
COPY cloud_server cloud_server
COPY experiments experiments
RUN fil-pip-install ".[server,robot]" && mkdir -p /var/lib/fil /tokens /robot && chown fil /var/lib/fil /tokens /robot
USER fil
EXPOSE 8000 5555
CMD ["fil-robot", "--help"]
