# One image for every FIL service: web (gunicorn), worker and flower (celery), init, and the robots.
# torch is pinned to its CPU build: pass the package index of PyTorch's CPU-only wheels with
#   docker compose build --build-arg TORCH_INDEX_URL=<that index>
# (without it pip takes the default index, whose torch wheel carries CUDA and is several GB).
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MPLBACKEND=Agg
WORKDIR /app
ARG TORCH_INDEX_URL=""
RUN if [ -n "$TORCH_INDEX_URL" ]; then pip install --index-url "$TORCH_INDEX_URL" torch==2.13.0; \
    else pip install torch==2.13.0; fi
COPY pyproject.toml README.md manage.py ./
COPY sim sim
COPY fil fil
COPY robot_client robot_client
COPY cloud_server cloud_server
RUN pip install . && useradd --create-home --uid 1000 fil && mkdir -p /var/lib/fil /tokens /robot \
    && chown fil /var/lib/fil /tokens /robot
USER fil
EXPOSE 8000 5555
CMD ["fil-robot", "--help"]
