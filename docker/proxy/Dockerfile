# The TLS proxy in front of the cloud (docker compose's `proxy` service): nginx and openssl from Debian's
# packages on any Debian bookworm image (the public debian:bookworm-slim by default; scripts/docker-local.sh
# builds it on the Debian base it makes itself). It makes a private CA and a server certificate at start-up
# when the certs volume has none, or serves the operator's own (docker/proxy/entrypoint.sh says how).
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
RUN apt-get update && apt-get install -y --no-install-recommends nginx openssl \
    && rm -rf /var/lib/apt/lists/* /etc/nginx/sites-enabled/* \
    && mkdir -p /certs
COPY nginx.conf /etc/fil-proxy/nginx.conf.in
COPY entrypoint.sh /usr/local/bin/fil-proxy
EXPOSE 80 443 5555
ENTRYPOINT ["fil-proxy"]
