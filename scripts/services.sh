#!/usr/bin/env bash
# Start (or stop) PostgreSQL and Redis for the production-configuration tests, on loopback only, in a
# temporary folder. Prints the URLs to export. Usage:
#   eval "$(scripts/services.sh start /tmp/fil-services)"    then    scripts/services.sh stop /tmp/fil-services
set -euo pipefail
cmd=${1:?start or stop}
root=${2:-/tmp/fil-services}
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
pg_port=${FIL_PG_PORT:-$(free_port)}
redis_port=${FIL_REDIS_PORT:-$(free_port)}
pgbin=$(dirname "$(command -v initdb || ls /usr/lib/postgresql/*/bin/initdb | tail -1)")
as_pg() {  # PostgreSQL refuses to run as root: use the postgres user where we are root
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
case $cmd in
start)
  mkdir -p "$root"
  if [ "$(id -u)" = 0 ]; then id postgres >/dev/null 2>&1 || useradd --system --no-create-home postgres; chown -R postgres "$root"; fi
  if [ ! -f "$root/pg/PG_VERSION" ]; then
    as_pg "$pgbin/initdb" -D "$root/pg" -U fil --auth=trust -E UTF8 >/dev/null
  fi
  as_pg "$pgbin/pg_ctl" -D "$root/pg" -l "$root/pg.log" -w \
    -o "-c listen_addresses=127.0.0.1 -c port=$pg_port -c unix_socket_directories=$root -c fsync=off" start >/dev/null
  redis-server --bind 127.0.0.1 --port "$redis_port" --daemonize yes --dir "$root" \
    --pidfile "$root/redis.pid" --logfile "$root/redis.log" --save "" --appendonly no >/dev/null
  for _ in $(seq 50); do redis-cli -p "$redis_port" ping >/dev/null 2>&1 && break; sleep 0.1; done
  echo "export FIL_TEST_POSTGRES_URL=postgres://fil@127.0.0.1:$pg_port/postgres"
  echo "export FIL_TEST_REDIS_URL=redis://127.0.0.1:$redis_port"
  echo "export FIL_TEST_SERVICES_DIR=$root"
  ;;
restart-pg)  # the fault tests restart PostgreSQL under load (same port and options: pg_ctl keeps them)
  as_pg "$pgbin/pg_ctl" -D "$root/pg" -m fast -w restart >/dev/null
  ;;
stop)
  as_pg "$pgbin/pg_ctl" -D "$root/pg" -m fast stop >/dev/null 2>&1 || true
  [ -f "$root/redis.pid" ] && kill "$(cat "$root/redis.pid")" 2>/dev/null || true
  ;;
*) echo "usage: $0 start|stop|restart-pg [folder]" >&2; exit 2 ;;
esac
