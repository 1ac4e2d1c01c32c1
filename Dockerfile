FROM python:3.11-slim
WORKDIR /app
# torch is pinned; pass the package index of a CPU-only build with --build-arg TORCH_INDEX_URL=... to
# avoid the large CUDA wheels (the deployment issue wires this up for the full stack).
ARG TORCH_INDEX_URL=""
RUN if [ -n "$TORCH_INDEX_URL" ]; then pip install --no-cache-dir --index-url "$TORCH_INDEX_URL" torch==2.13.0; \
    else pip install --no-cache-dir torch==2.13.0; fi
COPY pyproject.toml README.md ./
COPY sim sim
COPY fil fil
COPY robot_client robot_client
COPY cloud_server cloud_server
COPY manage.py ./
RUN pip install --no-cache-dir .
CMD ["fil-sim", "--help"]
