#!/usr/bin/env bash
# Run the network demo of docker-compose.yml and exit with the orchestrator's
# exit code. Assumes rrmpc:latest exists (`make image`).
#
# Why not `compose up --abort-on-container-exit --exit-code-from orchestrator`:
# that stops every container as soon as ANY one exits, so a role that finishes
# cleanly a moment before the orchestrator gets the orchestrator killed while
# it still writes metrics and figures. Here the orchestrator alone decides the
# end: the script waits for it, shows every role's exit code, then tears down.
# A role that dies with a non-zero code gives the orchestrator ROLE_GRACE
# seconds to notice and finish before the demo is stopped as failed.
#
#   SCENARIO, METHOD     passed to the orchestrator (see docker-compose.yml)
#   OUT=name             run directory under runs/ (default compose/<UTC time>)
#   COMPOSE_TIMEOUT=s    give up after this long (default 3600)
#   ROLE_GRACE=s         see above (default 30)
#   KEEP=1               leave the stopped containers for inspection (no down)
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
export COMPOSE_PROJECT_NAME="${COMPOSE_PROJECT_NAME:-rrmpc}"
timeout_s="${COMPOSE_TIMEOUT:-3600}"
grace="${ROLE_GRACE:-30}"
export OUT="${OUT:-compose/$(date -u +%Y%m%dT%H%M%SZ)}"

if docker compose version >/dev/null 2>&1; then compose=(docker compose)
elif command -v docker-compose >/dev/null 2>&1; then compose=(docker-compose)
else echo "neither 'docker compose' nor 'docker-compose' is available" >&2; exit 2; fi
log() { printf '[compose-demo] %s\n' "$*" >&2; }

docker image inspect rrmpc:latest >/dev/null 2>&1 || { log "no image rrmpc:latest: run 'make image'"; exit 2; }
mkdir -p runs   # bind-mounted at /runs; created here so it is not made by the daemon

logs_pid=
cleanup() {
    [[ -n "$logs_pid" ]] && kill "$logs_pid" 2>/dev/null || true
    if [[ "${KEEP:-0}" != 1 ]]; then "${compose[@]}" down --remove-orphans >/dev/null 2>&1 || true; fi
}
trap cleanup EXIT

"${compose[@]}" down --remove-orphans >/dev/null 2>&1 || true
log "starting (${compose[*]}, project $COMPOSE_PROJECT_NAME, scenario ${SCENARIO:-auv-long-dos}, method ${METHOD:-proposed}, out runs/$OUT)"
start=$(date +%s)
if ! "${compose[@]}" up --detach; then
    log "start failed; orchestrator log:"
    "${compose[@]}" logs --no-color orchestrator >&2 || true
    exit 1
fi
"${compose[@]}" logs --follow --no-color &
logs_pid=$!

state() { docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$1"; }
orch="$("${compose[@]}" ps -q orchestrator)"
roles=()
for svc in $("${compose[@]}" config --services); do
    [[ "$svc" == orchestrator ]] || roles+=("$svc")
done
failed_at=
rc=
while :; do
    read -r status code < <(state "$orch")
    if [[ "$status" == exited || "$status" == dead ]]; then rc=$code; break; fi
    now=$(date +%s)
    if (( now - start > timeout_s )); then log "timed out after ${timeout_s} s"; rc=124; break; fi
    if [[ -z "$failed_at" ]]; then
        for svc in "${roles[@]}"; do
            cid="$("${compose[@]}" ps -q "$svc")"
            read -r s c < <(state "$cid")
            if [[ "$s" == exited && "$c" != 0 ]]; then
                log "$svc exited with code $c; giving the orchestrator ${grace} s"
                failed_at=$now
            fi
        done
    elif (( now - failed_at > grace )); then
        log "orchestrator still running ${grace} s after a role failed; stopping"
        rc=1; break
    fi
    sleep 1
done
sleep 1   # let the log follower print the last lines
"${compose[@]}" stop >/dev/null 2>&1 || true
"${compose[@]}" ps >&2 || true
log "orchestrator exit code $rc after $(( $(date +%s) - start )) s; results in runs/$OUT"
exit "$rc"
