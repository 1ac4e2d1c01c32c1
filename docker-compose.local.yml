# The local route (scripts/docker-local.sh), for machines that cannot pull public images: PostgreSQL and
# Redis from Debian's packages, and the TLS proxy built on the Debian base that script makes with
# debootstrap. Used only on that route, on top of docker-compose.yml:
#   docker compose -f docker-compose.yml -f docker-compose.local.yml up
services:
  db:
    image: fil-local/postgres:15
  redis:
    image: fil-local/redis:7
  proxy:
    build:
      args:
        BASE_IMAGE: fil-local/debian:bookworm
