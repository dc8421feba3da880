#!/usr/bin/env bash
# The compose cluster, tested for real on the local Docker engine.
#
# Builds a Debian base image with debootstrap (no registry is needed), the neatwalk image
# from host-built binaries (release, or dev with NEATWALK_COMPOSE_PROFILE=dev), starts deploy/docker-compose.yml with 3 workers,
# submits assets/experiments/xor.toml and a short biped experiment from the host through
# the published port, kills one worker container in the middle of the biped run, and
# checks that both results are identical to an embedded run of the same files and seeds.
# Everything it creates is removed on exit, also on failure (the base image is kept as a
# cache: remove `neatwalk-base:bookworm` to rebuild it).
#
#   bash deploy/test-compose.sh            # NEATWALK_COMPOSE_TIMEOUT=900 to allow longer
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

DEADLINE=$((SECONDS + ${NEATWALK_COMPOSE_TIMEOUT:-900}))
BASE_IMAGE=${NEATWALK_BASE_IMAGE:-neatwalk-base:bookworm}
MIRROR=${NEATWALK_DEBIAN_MIRROR:-http://deb.debian.org/debian}
IMAGE=neatwalk:compose-test-$$
PROJECT=neatwalktest$$
# The binaries put in the image: release (the default, what deploy/Dockerfile ships) or
# dev (what `cargo test` has just built; .ci/run uses it to save a second full build).
PROFILE=${NEATWALK_COMPOSE_PROFILE:-release}
case $PROFILE in
    release) BIN=$ROOT/target/release BUILD=(cargo build --release --locked --bin coordinator --bin worker) ;;
    # `cargo test --workspace` builds these binaries with the workspace's features; a plain
    # `cargo build --bin` would resolve other features and rebuild half the dependencies.
    dev) BIN=$ROOT/target/debug BUILD=(cargo test --workspace --locked --no-run) ;;
    *) echo "NEATWALK_COMPOSE_PROFILE must be release or dev, got $PROFILE" >&2; exit 2 ;;
esac
WORK=$(mktemp -d /tmp/neatwalk-compose.XXXXXX)
CLIENT_TOKEN=client-$RANDOM$RANDOM
WORKER_TOKEN=worker-$RANDOM$RANDOM

log() { echo "[compose-test $(date +%T)] $*"; }
fail() { log "FAILED: $*"; exit 1; }
remaining() { echo $((DEADLINE - SECONDS)); }
compose() {
    NEATWALK_IMAGE=$IMAGE NEATWALK_ENV_FILE=$WORK/tokens.env NEATWALK_PORT=$PORT \
        docker-compose -p "$PROJECT" -f "$ROOT/deploy/docker-compose.yml" "$@"
}
client() { "$BIN/coordinator" --addr "http://127.0.0.1:$PORT" --token "$CLIENT_TOKEN" "$@"; }

cleanup() {
    local rc=$?
    if [ -n "${PORT:-}" ]; then
        if [ $rc -ne 0 ]; then
            log "coordinator logs (last 40 lines):"
            compose logs --no-color --tail=40 coordinator 2>&1 || true
        fi
        compose down -v --remove-orphans >/dev/null 2>&1 || true
    fi
    docker rmi -f "$IMAGE" >/dev/null 2>&1 || true
    rm -rf "$WORK"
    exit $rc
}
trap cleanup EXIT

# 1. The base image: a minimal Debian made locally, kept for the next run.
if docker image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
    log "base image $BASE_IMAGE already present"
else
    command -v debootstrap >/dev/null || fail "debootstrap is not installed (apt-get install debootstrap)"
    log "building $BASE_IMAGE with debootstrap --variant=minbase bookworm from $MIRROR"
    timeout "$(remaining)" debootstrap --variant=minbase bookworm "$WORK/rootfs" "$MIRROR" >"$WORK/debootstrap.log" 2>&1 \
        || { tail -20 "$WORK/debootstrap.log"; fail "debootstrap"; }
    tar -C "$WORK/rootfs" -c . | docker import - "$BASE_IMAGE" >/dev/null
    rm -rf "$WORK/rootfs"
fi

# 2. The image, from the binaries built on this host.
log "${BUILD[*]}"
"${BUILD[@]}"
mkdir "$WORK/context"
cp "$BIN/coordinator" "$BIN/worker" deploy/Dockerfile "$WORK/context/"
docker build -q -f "$WORK/context/Dockerfile" --build-arg BASE="$BASE_IMAGE" -t "$IMAGE" "$WORK/context" >/dev/null
[ "$(docker run --rm "$IMAGE" id -u)" = 10001 ] || fail "the image does not run as uid 10001"
log "image $IMAGE built; runs as uid 10001; $(docker run --rm "$IMAGE" coordinator --version)"

# 3. The cluster: one coordinator, three workers.
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
printf 'NEATWALK_CLIENT_TOKEN=%s\nNEATWALK_WORKER_TOKEN=%s\n' "$CLIENT_TOKEN" "$WORKER_TOKEN" >"$WORK/tokens.env"
log "docker-compose up --scale worker=3 (port $PORT)"
compose up -d --scale worker=3 >"$WORK/up.log" 2>&1 || { cat "$WORK/up.log"; fail "compose up"; }
COORD=$(compose ps -q coordinator)
until [ "$(docker inspect -f '{{.State.Health.Status}}' "$COORD")" = healthy ]; do
    [ "$(remaining)" -gt 0 ] || fail "the coordinator never became healthy"
    sleep 1
done
client health >/dev/null || fail "coordinator health from the host"
[ "$(compose ps -q worker | wc -l)" -eq 3 ] || fail "expected 3 worker containers"
log "coordinator healthy (its healthcheck is \`coordinator health\`), 3 workers up"

# A client with a wrong token is refused.
if "$BIN/coordinator" --addr "http://127.0.0.1:$PORT" --token wrong list >/dev/null 2>&1; then
    fail "a client with a wrong token was accepted"
fi
log "a client with a wrong token is refused"

# 4. Two experiments: the shipped XOR file, and a short standing run long enough to be
#    interrupted.
sed -e 's/^generations = .*/generations = 8/' assets/experiments/stand.toml >"$WORK/stand-short.toml"
sed -i -e 's/^episode_seconds = .*/episode_seconds = 3.0/' "$WORK/stand-short.toml"

status_field() { client status "$1" --json | python3 -c "import json,sys; print(json.load(sys.stdin)[\"$2\"])"; }
wait_for() { # id, generations (or "end")
    while :; do
        local state done_
        state=$(status_field "$1" state)
        done_=$(status_field "$1" generations_done)
        if [ "$state" != EXPERIMENT_STATE_RUNNING ] || { [ "$2" != end ] && [ "$done_" -ge "$2" ]; }; then
            echo "$state $done_"
            return
        fi
        [ "$(remaining)" -gt 0 ] || fail "experiment $1 still $state at generation $done_"
        sleep 0.2
    done
}

XOR_ID=$(client submit assets/experiments/xor.toml)
STAND_ID=$(client submit "$WORK/stand-short.toml")
log "submitted xor ($XOR_ID) and stand-short ($STAND_ID)"

# 5. Kill one worker while the standing run is between generations 1 and 8.
read -r state done_ < <(wait_for "$STAND_ID" 1)
[ "$state" = EXPERIMENT_STATE_RUNNING ] || fail "stand-short ended ($state) before a worker could be killed"
# `sed -n 1p` reads all its input: `head -1` could close the pipe early, and under
# pipefail the writer's SIGPIPE would end the test (exit 141).
VICTIM=$(compose ps -q worker | sed -n 1p)
docker kill "$VICTIM" >/dev/null
log "killed worker container ${VICTIM:0:12} at generation $done_ of 8"

for id in "$XOR_ID" "$STAND_ID"; do
    read -r state done_ < <(wait_for "$id" end)
    [ "$state" = EXPERIMENT_STATE_FINISHED ] || fail "experiment $id ended as $state"
    log "experiment $id finished after $done_ generations"
done

# 6. The same files run embedded on the host, and the results compared.
outcome() { # results dir -> what must be identical (stats without timing columns, best genomes)
    python3 - "$1" <<'EOF'
import csv, json, pathlib, sys
d = pathlib.Path(sys.argv[1])
rows = list(csv.reader(open(d / "stats.csv")))
timing = {rows[0].index("evaluations_per_second"), rows[0].index("wall_ms")}
for r in rows:
    print(",".join(c for i, c in enumerate(r) if i not in timing))
for p in sorted((d / "best").glob("gen-*.json")):
    v = json.load(open(p))
    print(v["genome_id"], json.dumps(v["fitness"]), json.dumps(v["genome"], sort_keys=True))
EOF
}
for pair in "xor:$XOR_ID:assets/experiments/xor.toml" "stand-short:$STAND_ID:$WORK/stand-short.toml"; do
    IFS=: read -r name id file <<<"$pair"
    compose exec -T coordinator coordinator report "$id" --data /data/store --out "/tmp/report-$id" >/dev/null 2>&1 \
        || fail "coordinator report $id in the container"
    docker cp "$COORD:/tmp/report-$id" "$WORK/served-$name" >/dev/null
    "$BIN/coordinator" run "$file" --workers 2 --out "$WORK/embedded-$name" >/dev/null 2>&1 || fail "embedded run of $file"
    outcome "$WORK/served-$name" >"$WORK/served-$name.txt"
    outcome "$WORK/embedded-$name" >"$WORK/embedded-$name.txt"
    if ! cmp -s "$WORK/served-$name.txt" "$WORK/embedded-$name.txt"; then
        diff "$WORK/served-$name.txt" "$WORK/embedded-$name.txt" | sed -n 1,10p
        fail "$name: the cluster's results differ from the embedded run"
    fi
    log "$name: $((($(wc -l <"$WORK/served-$name.txt") - 1) / 2)) generations identical to the embedded run (stats and best genomes)"
done

log "PASSED in ${SECONDS}s"
