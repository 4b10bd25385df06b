#!/usr/bin/env bash
# The orchestrator service's entry point in the compose demos, installed in the
# image as /usr/local/bin/compose-orchestrator:
#
#   compose-orchestrator rrmpc run SCENARIO ... --run-id compose-@RUN@ --secrets-dir DIR ... --out /runs/compose/@RUN@
#
# Before it starts its arguments it
#   1. empties DIR, the secrets volume every service mounts: the previous run's
#      certificates, key rings and markers go, and no role can pick up a stale
#      file (rrmpc run then writes this run's fresh CA, certificates, Zenoh
#      configs and key rings there, before its router listens);
#   2. draws the run nonce (unless RRMPC_RUN_NONCE is set already), exports it
#      as RRMPC_RUN_NONCE, which rrmpc run takes as its nonce, and writes it to
#      DIR/run-nonce (mode 0600), where each role started with --secrets-dir DIR
#      reads it: a role joins only the orchestrator it was started for;
#   3. replaces @RUN@ in the arguments by a fresh run token, the UTC time and
#      four random hex digits (20250101T120000Z-3fa2), and @UTC@ by the UTC time
#      alone, so every `docker-compose up` has its own run id and writes its
#      own results directory; the resulting --run-id goes to DIR/run-id, where
#      a role started with --secrets-dir DIR and no --run-id reads it.
# It then runs them and, when they exit, writes DIR/run-ended
# ({"run_id": ..., "code": N}): a role still waiting to join this run gives up
# at once with one line (exit 2) instead of waiting out its timeouts. SIGTERM
# and SIGINT are passed on to rrmpc run (which ends the run cleanly, recording
# kept); the entry point exits with its exit code.
set -euo pipefail

log() { printf 'compose-orchestrator: %s\n' "$*" >&2; }

(( $# )) || { log "error: no command to run (compose-orchestrator rrmpc run ...)"; exit 2; }
dir=
prev=
for arg in "$@"; do
    [[ "$prev" == --secrets-dir ]] && dir="$arg"
    [[ "$arg" == --secrets-dir=* ]] && dir="${arg#--secrets-dir=}"
    prev="$arg"
done
if [[ -z "$dir" || "$dir" != /?* ]]; then
    log "error: the command needs --secrets-dir /ABSOLUTE/DIR (the shared secrets volume)"; exit 2
fi
[[ "$dir" == / ]] && { log "error: --secrets-dir / would empty the root file system"; exit 2; }

umask 077
mkdir -p "$dir"
find "$dir" -mindepth 1 -delete
nonce="${RRMPC_RUN_NONCE:-$(od -An -tx1 -N16 /dev/urandom | tr -d ' \n')}"
printf '%s\n' "$nonce" >"$dir/run-nonce"
export RRMPC_RUN_NONCE="$nonce"

utc="$(date -u +%Y%m%dT%H%M%SZ)"
token="$utc-$(od -An -tx1 -N2 /dev/urandom | tr -d ' \n')"
args=()
for arg in "$@"; do arg="${arg//@RUN@/$token}"; args+=("${arg//@UTC@/$utc}"); done

run_id=
prev=
for arg in "${args[@]}"; do
    [[ "$prev" == --run-id ]] && run_id="$arg"
    [[ "$arg" == --run-id=* ]] && run_id="${arg#--run-id=}"
    prev="$arg"
done
if [[ -n "$run_id" ]]; then
    [[ "$run_id" =~ ^[A-Za-z0-9_-]{1,64}$ ]] || { log "error: --run-id $run_id: need 1-64 chars of [A-Za-z0-9_-]"; exit 2; }
    printf '%s\n' "$run_id" >"$dir/run-id"
fi

# Not exec: the exit code is written for the roles first. The child is started
# in the background, where a non-interactive shell ignores SIGINT for it, so
# both signals are passed on as SIGTERM (rrmpc run treats it as SIGINT).
child=
forward() { [[ -n "$child" ]] && kill -TERM "$child" 2>/dev/null || true; }
trap forward TERM INT
"${args[@]}" &
child=$!
rc=0
while :; do
    wait "$child" && rc=0 || rc=$?
    kill -0 "$child" 2>/dev/null || break   # wait was cut short by a signal: wait again
done
# A signal that cut wait short just as the child ended leaves rc at 128 + signal; the
# child's own status is still there for wait (127: none left to collect).
if (( rc > 128 )); then
    wait "$child" 2>/dev/null && r=0 || r=$?
    (( r != 127 )) && rc=$r
fi
printf '{"run_id": "%s", "code": %d}\n' "$run_id" "$rc" >"$dir/run-ended"
exit "$rc"
