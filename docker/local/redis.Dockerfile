# Redis from Debian's packages, for machines that cannot pull the public redis image (redis-cli included,
# for the compose healthcheck). The broker's queue needs no persistence here.
ARG BASE_IMAGE=fil-local/debian:bookworm
FROM ${BASE_IMAGE}
RUN apt-get update && apt-get install -y --no-install-recommends redis-server && rm -rf /var/lib/apt/lists/*
USER redis
EXPOSE 6379
CMD ["redis-server", "--bind", "0.0.0.0", "--protected-mode", "no", "--save", "", "--appendonly", "no"]
