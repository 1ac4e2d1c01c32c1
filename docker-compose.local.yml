# The local route (scripts/docker-local.sh), for machines that cannot pull public images: PostgreSQL and
# Redis from Debian's packages, built by that script on a Debian base it makes with debootstrap. Used only
# on that route, on top of docker-compose.yml:
#   docker compose -f docker-compose.yml -f docker-compose.local.yml up
services:
  db:
    image: fil-local/postgres:15
  redis:
    image: fil-local/redis:7
