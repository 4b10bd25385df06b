#!/usr/bin/env bash
# Run a compose demo and exit with the orchestrator's exit code. Builds
# rrmpc:latest through compose when it is missing (the compose files' build:
# section, from BASE_IMAGE; the wheelhouse must be there: `make wheelhouse`).
#
#   docker/compose-demo.sh                             # docker-compose.yml (AUV)
#   docker/compose-demo.sh docker-compose.fleet.yml    # the fleet
#   COMPOSE_FILE=docker-compose.fleet.yml:my-fleet.yml docker/compose-demo.sh
#
# The compose files come from the arguments, else from COMPOSE_FILE (compose's
# own variable, colon-separated; later files override earlier ones), else
# docker-compose.yml. The first file names the defaults: docker-compose.X.yml
# runs as project rrmpc-X with results in runs/compose-X/<UTC time>;
# docker-compose.yml as project rrmpc in runs/compose/<UTC time>. Separate
# projects keep one demo's `down --remove-orphans` off the other's containers.
# Relative paths in the files (./runs, a mounted scenario) are relative to the
# repository's top level, wherever the file itself is.
#
# Why not `compose up --abort-on-container-exit --exit-code-from orchestrator`:
# that stops every container as soon as ANY one exits, so a role that finishes
# cleanly a moment before the orchestrator gets the orchestrator killed while
# it still writes metrics and figures. Here the orchestrator alone decides the
# end: the script waits for it, shows every role's exit code, then tears down.
# A role that dies with a non-zero code gives the orchestrator ROLE_GRACE
# seconds to notice and finish before the demo is stopped as failed.
#
#   SCENARIO, METHOD     passed to the orchestrator (see the compose file)
#   OUT=name             run directory under runs/ (default above)
#   COMPOSE_PROJECT_NAME default above
#   COMPOSE_TIMEOUT=s    give up after this long (default 3600)
#   ROLE_GRACE=s         see above (default 30)
#   KEEP=1               leave the stopped containers (and the secrets volume) for
#                        inspection (no down)
#   OUTSIDER=0           skip the outsider probe (default 1: once the roles run,
#                        docker/compose-outsider.sh tries to join from a container
#                        that is none of them; the demo fails if it gets in)
#   HOST_CHECK=0         skip the host comparison (default 1 when .venv/bin/rrmpc
#                        exists: the run's scenario.toml is run again on the host
#                        with --in-process and every array of trajectory.npz must
#                        be equal, NaNs included)
#
# The secrets volume (this run's CA, certificates, Zenoh configs, key rings and
# run nonce; docker/compose-orchestrator.sh fills it afresh at every start) is
# removed with the containers (`down --volumes`).
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
log() { printf '[compose-demo] %s\n' "$*" >&2; }

if (( $# )); then files=("$@")
elif [[ -n "${COMPOSE_FILE:-}" ]]; then IFS=: read -r -a files <<<"$COMPOSE_FILE"
else files=(docker-compose.yml); fi
unset COMPOSE_FILE   # the -f options below say it all
file_args=()
for f in "${files[@]}"; do
    [[ -f "$f" ]] || { log "no compose file $f (paths are relative to $root)"; exit 2; }
    file_args+=(-f "$f")
done
first="$(basename "${files[0]}")"
case "$first" in
    docker-compose.yml | docker-compose.yaml) tag= ;;
    docker-compose.*.yml | docker-compose.*.yaml) tag="${first#docker-compose.}"; tag="-${tag%.y*ml}" ;;
    *) tag="-${first%.y*ml}" ;;
esac
export COMPOSE_PROJECT_NAME="${COMPOSE_PROJECT_NAME:-rrmpc$tag}"
timeout_s="${COMPOSE_TIMEOUT:-3600}"
grace="${ROLE_GRACE:-30}"
export OUT="${OUT:-compose$tag/$(date -u +%Y%m%dT%H%M%SZ)}"

if docker compose version >/dev/null 2>&1; then compose=(docker compose)
elif command -v docker-compose >/dev/null 2>&1; then compose=(docker-compose)
else log "neither 'docker compose' nor 'docker-compose' is available"; exit 2; fi
# Relative paths in every file (./runs) are relative to the repository, wherever the file is.
compose+=(--project-directory "$root" "${file_args[@]}")

if ! docker image inspect rrmpc:latest >/dev/null 2>&1; then
    log "no image rrmpc:latest: building it (${compose[*]} build, base ${BASE_IMAGE:-python:3.11-slim})"
    build_args=(); [[ "${compose[0]}" == docker-compose ]] && build_args=(--force-rm)   # v1 keeps a failed step's container otherwise
    "${compose[@]}" build "${build_args[@]}" orchestrator >/dev/null || { log "the build failed (is the wheelhouse there? make wheelhouse)"; exit 2; }
fi
mkdir -p runs   # bind-mounted at /runs; created here so it is not made by the daemon

logs_pid=
cleanup() {
    [[ -n "$logs_pid" ]] && kill "$logs_pid" 2>/dev/null || true
    if [[ "${KEEP:-0}" != 1 ]]; then "${compose[@]}" down --remove-orphans --volumes >/dev/null 2>&1 || true; fi
}
trap cleanup EXIT

"${compose[@]}" down --remove-orphans --volumes >/dev/null 2>&1 || true
log "starting (${compose[*]}, project $COMPOSE_PROJECT_NAME${SCENARIO:+, scenario $SCENARIO}${METHOD:+, method $METHOD}, out runs/$OUT)"
start=$(date +%s)
if ! "${compose[@]}" up --detach; then
    log "start failed; orchestrator log:"
    "${compose[@]}" logs --no-color orchestrator >&2 || true
    exit 1
fi
"${compose[@]}" logs --follow --no-color &
logs_pid=$!
outsider_pid=
if [[ "${OUTSIDER:-1}" != 0 ]]; then
    # While the run is under way (up --detach returns once every role started).
    "$root/docker/compose-outsider.sh" "$COMPOSE_PROJECT_NAME" &
    outsider_pid=$!
fi

state() { docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$1"; }
# -a: compose v2 lists only running containers without it (v1 lists all).
orch="$("${compose[@]}" ps -a -q orchestrator)"
# Container ids looked up once: each compose call costs ~0.3 s, too much per
# role per poll with a fleet's worth of controllers.
roles=(); role_ids=()
for svc in $("${compose[@]}" config --services); do
    [[ "$svc" == orchestrator ]] && continue
    roles+=("$svc"); role_ids+=("$("${compose[@]}" ps -a -q "$svc")")
done
failed_at=
rc=
while :; do
    read -r status code < <(state "$orch")
    if [[ "$status" == exited || "$status" == dead ]]; then rc=$code; break; fi
    now=$(date +%s)
    if (( now - start > timeout_s )); then log "timed out after ${timeout_s} s"; rc=124; break; fi
    if [[ -z "$failed_at" ]]; then
        for n in "${!roles[@]}"; do
            read -r s c < <(state "${role_ids[$n]}")
            if [[ "$s" == exited && "$c" != 0 ]]; then
                log "${roles[$n]} exited with code $c; giving the orchestrator ${grace} s"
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
# The roles (and routers, jammers) leave by themselves once run-ended is there, a second after
# it: give them up to 10 s before stopping what is left (a stop ends a lingering one with
# SIGTERM, exit 143, which with 19 containers was most of them).
linger_end=$(( $(date +%s) + 10 ))
while (( $(date +%s) < linger_end )); do
    left=0
    for id in "${role_ids[@]}"; do
        [[ "$(docker inspect -f '{{.State.Status}}' "$id" 2>/dev/null)" == running ]] && { left=1; break; }
    done
    (( left )) || break
    sleep 0.5
done
"${compose[@]}" stop >/dev/null 2>&1 || true
"${compose[@]}" ps >&2 || true
log "orchestrator exit code $rc after $(( $(date +%s) - start )) s; results in runs/$OUT"
if [[ -n "$outsider_pid" ]]; then
    orc=0; wait "$outsider_pid" || orc=$?
    if (( orc != 0 )); then
        log "outsider probe exit code $orc (docker/compose-outsider.sh: 1 = an outsider got in, 3 = inconclusive)"
        (( rc == 0 )) && rc=$(( orc == 1 ? 1 : orc ))
    fi
fi
if (( rc == 0 )) && [[ "${HOST_CHECK:-1}" != 0 ]]; then
    if [[ -x .venv/bin/rrmpc ]]; then
        host_out="$(mktemp -d)"
        host_start=$(date +%s)
        if .venv/bin/rrmpc run "runs/$OUT/scenario.toml" --in-process --no-figures --quiet --out "$host_out/run" >/dev/null &&
           .venv/bin/python docker/same_trajectory.py "runs/$OUT/trajectory.npz" "$host_out/run/trajectory.npz" \
               "[compose-demo] trajectory.npz vs the host's --in-process run:"
        then log "host check done in $(( $(date +%s) - host_start )) s"
        else rc=1; log "host check FAILED"; fi
        rm -rf "$host_out"
    else
        log "no .venv/bin/rrmpc: host comparison skipped (make .venv/.installed-stamp)"
    fi
fi
exit "$rc"
