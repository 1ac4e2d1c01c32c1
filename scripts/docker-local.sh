#!/usr/bin/env bash
# The local route to docker compose, for machines that cannot pull public images (as root):
#
#   scripts/docker-local.sh start DIR      install docker.io, docker-compose and debootstrap from Debian's
#                                          packages if missing; start a Docker daemon of our own with its
#                                          data, socket and pid file in DIR; print `export DOCKER_HOST=...`
#   scripts/docker-local.sh build          (DOCKER_HOST set) build the images: a Debian base made with
#                                          debootstrap from this machine's apt source, fil-local/postgres:15,
#                                          fil-local/redis:7 and fil-proxy from Debian's packages, and
#                                          fil-cloud from the project's Dockerfile on that base
#   scripts/docker-local.sh compose ARGS   docker-compose with docker-compose.local.yml on top of the real file
#   scripts/docker-local.sh stop DIR       stop exactly the daemon started in DIR (by its pid) and remove DIR
#   scripts/docker-local.sh compose-test [ARGS]
#                                          all of it in a temporary folder: start, build, scripts/compose_test.py
#                                          ARGS (the whole compose file up, checked from the host, down), stop;
#                                          e.g. --setting FIL_RGB_PRESET=fine96 (make compose-test COMPOSE_ARGS=...)
#
# Nothing of this machine is committed or kept in an image layer: the apt source is read from the apt
# configuration at run time, and the CA bundle and the CPU torch wheel that pip's configuration names are
# served on loopback for the length of the build only (docker/pip-install.sh fetches them per step).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
DOCKER=/usr/bin/docker
[ -x "$DOCKER" ] || DOCKER=docker
export DOCKER_BUILDKIT=0 # the classic builder of Debian's docker.io, with --network host
SUITE=bookworm
BASE=fil-local/debian:$SUITE

log() { printf '[docker-local %(%H:%M:%S)T] %s\n' -1 "$*" >&2; }

ensure_packages() {
    local missing=()
    command -v dockerd >/dev/null || missing+=(docker.io)
    command -v docker-compose >/dev/null || missing+=(docker-compose)
    command -v debootstrap >/dev/null || missing+=(debootstrap)
    if [ ${#missing[@]} -gt 0 ]; then
        log "installing ${missing[*]} from Debian's packages"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    fi
}

start_daemon() {
    local dir=$1
    ensure_packages
    mkdir -p "$dir"
    if [ -f "$dir/dockerd.pid" ] && kill -0 "$(cat "$dir/dockerd.pid")" 2>/dev/null; then
        echo "export DOCKER_HOST=unix://$dir/docker.sock"
        return
    fi
    # no default bridge (docker0), so it does not meet another daemon's; compose makes its own network
    dockerd --data-root "$dir/data" --exec-root "$dir/exec" --pidfile "$dir/dockerd.pid" \
        --host "unix://$dir/docker.sock" --bridge none --storage-driver overlay2 >"$dir/dockerd.log" 2>&1 &
    local i
    for i in $(seq 60); do
        if DOCKER_HOST="unix://$dir/docker.sock" "$DOCKER" info >/dev/null 2>&1; then
            log "dockerd $(cat "$dir/dockerd.pid") is up, data in $dir"
            echo "export DOCKER_HOST=unix://$dir/docker.sock"
            return
        fi
        sleep 1
    done
    tail -20 "$dir/dockerd.log" >&2
    log "dockerd did not start"
    return 1
}

stop_daemon() {
    local dir=$1 pid i
    if [ -f "$dir/dockerd.pid" ]; then
        pid=$(cat "$dir/dockerd.pid")
        if kill -0 "$pid" 2>/dev/null; then
            # containers first, so that no volume or overlay mount outlives the daemon
            DOCKER_HOST="unix://$dir/docker.sock" "$DOCKER" ps -q | xargs -r env DOCKER_HOST="unix://$dir/docker.sock" "$DOCKER" kill >/dev/null 2>&1 || true
            kill -TERM "$pid"
            for i in $(seq 60); do kill -0 "$pid" 2>/dev/null || break; sleep 1; done
            if kill -0 "$pid" 2>/dev/null; then
                log "dockerd $pid did not stop in 60 s; killing it"
                kill -KILL "$pid"
            fi
            log "dockerd $pid stopped"
        fi
    fi
    grep -o " $dir/[^ ]*" /proc/mounts | sort -r | xargs -r -n1 umount -l 2>/dev/null || true
    rm -rf "$dir"
}

apt_source() { # the Debian mirror this machine's apt uses, for the suite itself (not updates or security)
    apt-get indextargets --format '$(REPO_URI) $(RELEASE)' | awk -v s="$SUITE" '$2 == s {print $1; exit}'
}

base_image() {
    if "$DOCKER" image inspect "$BASE" >/dev/null 2>&1; then return; fi
    local tmp mirror
    tmp=$(mktemp -d /tmp/fil-rootfs.XXXXXX)
    mirror=$(apt_source)
    [ -n "$mirror" ] || { log "no apt source for $SUITE in this machine's apt configuration"; return 1; }
    log "debootstrap $SUITE (minbase, with python3) from this machine's apt source"
    debootstrap --variant=minbase --include=python3,ca-certificates "$SUITE" "$tmp/rootfs" "$mirror" \
        >"$tmp/debootstrap.log" 2>&1 || { tail -20 "$tmp/debootstrap.log" >&2; rm -rf "$tmp"; return 1; }
    # the image's apt reads the same sources as this machine (suite, updates, security)
    apt-get indextargets --format '$(REPO_URI) $(RELEASE)' | awk '$2 ~ /^'"$SUITE"'/ {print "deb " $1 " " $2 " main"}' \
        | sort -u >"$tmp/rootfs/etc/apt/sources.list"
    rm -rf "$tmp/rootfs/var/cache/apt/archives/"*.deb "$tmp/rootfs/var/lib/apt/lists/"*
    tar -C "$tmp/rootfs" -c . | "$DOCKER" import -c 'ENV LANG=C.UTF-8' - "$BASE" >/dev/null
    rm -rf "$tmp"
    log "base image $BASE: $("$DOCKER" image inspect -f '{{.Size}}' "$BASE" | awk '{printf "%.0f MB", $1/1e6}')"
}

pip_setting() { # a value of this machine's pip configuration (environment first), or nothing
    local env_name=$1 key=$2 value=${!1:-}
    if [ -z "$value" ]; then
        value=$(python3 -m pip config list 2>/dev/null | sed -n "s/^[a-z:.]*$key='\(.*\)'\$/\1/p" | head -1)
    fi
    printf '%s' "$value"
}

build_images() {
    local t0 serve port server cert links args=()
    t0=$(date +%s)
    base_image
    log "building fil-local/postgres:15 and fil-local/redis:7 from Debian's packages"
    "$DOCKER" build -q --network host --build-arg "BASE_IMAGE=$BASE" -t fil-local/postgres:15 \
        -f "$ROOT/docker/local/postgres.Dockerfile" "$ROOT/docker/local" >/dev/null
    "$DOCKER" build -q --network host --build-arg "BASE_IMAGE=$BASE" -t fil-local/redis:7 \
        -f "$ROOT/docker/local/redis.Dockerfile" "$ROOT/docker/local" >/dev/null
    log "building fil-proxy (nginx and openssl from Debian's packages)"
    "$DOCKER" build -q --network host --build-arg "BASE_IMAGE=$BASE" -t fil-proxy "$ROOT/docker/proxy" >/dev/null
    # what pip here needs, on loopback for this build only
    serve=$(mktemp -d /tmp/fil-build-files.XXXXXX)
    cert=$(pip_setting PIP_CERT cert)
    links=$(pip_setting PIP_FIND_LINKS find-links)
    if [ -n "$cert" ] && [ -f "$cert" ]; then cp "$cert" "$serve/ca.pem"; fi
    mkdir "$serve/wheels"
    if [ -n "$links" ] && [ -d "$links" ]; then
        find "$links" -maxdepth 1 -name 'torch-2.13.0+cpu-*.whl' -exec ln -s {} "$serve/wheels/" \;
    fi
    port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    python3 -m http.server --bind 127.0.0.1 --directory "$serve" "$port" >/dev/null 2>&1 &
    server=$!
    args+=(--build-arg "BASE_IMAGE=$BASE")
    [ -f "$serve/ca.pem" ] && args+=(--build-arg "BUILD_CA_URL=http://127.0.0.1:$port/ca.pem")
    [ -n "$(ls "$serve/wheels")" ] && args+=(--build-arg "BUILD_FIND_LINKS=http://127.0.0.1:$port/wheels/")
    [ -n "${TORCH_INDEX_URL:-}" ] && args+=(--build-arg "TORCH_INDEX_URL=$TORCH_INDEX_URL")
    log "building fil-cloud from the Dockerfile (CA bundle: $([ -f "$serve/ca.pem" ] && echo served || echo none);" \
        "local torch wheel: $(ls "$serve/wheels" | head -1)${TORCH_INDEX_URL:+; torch index given})"
    local status=0
    "$DOCKER" build --network host "${args[@]}" -t fil-cloud "$ROOT" >"$serve/build.log" 2>&1 || status=$?
    kill "$server" 2>/dev/null || true
    if [ $status -ne 0 ]; then
        tail -40 "$serve/build.log" >&2
        rm -rf "$serve"
        log "the fil-cloud build failed"
        return $status
    fi
    rm -rf "$serve"
    log "images built in $(($(date +%s) - t0)) s; fil-cloud is" \
        "$("$DOCKER" image inspect -f '{{.Size}}' fil-cloud | awk '{printf "%.2f GB", $1/1e9}')"
    echo "$(($(date +%s) - t0))"
}

compose() {
    exec docker-compose -f "$ROOT/docker-compose.yml" -f "$ROOT/docker-compose.local.yml" "$@"
}

TEST_DIR=""
compose_test() {
    local python build_s status=0
    TEST_DIR=$(mktemp -d /tmp/fil-docker.XXXXXX)
    trap 'stop_daemon "$TEST_DIR"' EXIT
    eval "$(start_daemon "$TEST_DIR")"
    export DOCKER_HOST
    build_s=$(build_images | tail -1)
    python=$ROOT/.venv/bin/python
    [ -x "$python" ] || python=python3
    "$python" "$ROOT/scripts/compose_test.py" --override "$ROOT/docker-compose.local.yml" \
        --build-seconds "$build_s" "$@" || status=$?
    return $status
}

case "${1:-}" in
start) start_daemon "${2:?usage: $0 start DIR}" ;;
stop) stop_daemon "${2:?usage: $0 stop DIR}" ;;
build) build_images >/dev/null ;;
compose) shift; compose "$@" ;;
compose-test) shift; compose_test "$@" ;;
*)
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
    ;;
esac
