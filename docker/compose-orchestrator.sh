#!/usr/bin/env bash
# The orchestrator service's entry point in the compose demos, installed in the
# image as /usr/local/bin/compose-orchestrator:
#
#   compose-orchestrator rrmpc run SCENARIO ... --secrets-dir DIR ... --out /runs/compose/@UTC@
#
# Before it execs its arguments it
#   1. empties DIR, the secrets volume every service mounts: the previous run's
#      certificates and key rings go, and no role can pick up a stale file
#      (rrmpc run then writes this run's fresh CA, certificates, Zenoh configs
#      and key rings there, before its router listens);
#   2. draws the run nonce (unless RRMPC_RUN_NONCE is set already), exports it
#      as RRMPC_RUN_NONCE, which rrmpc run takes as its nonce, and writes it to
#      DIR/run-nonce (mode 0600), where each role started with --secrets-dir DIR
#      reads it: a role joins only the orchestrator it was started for;
#   3. replaces @UTC@ in the arguments by the current UTC time (20250101T120000Z),
#      so every `docker-compose up` writes a fresh results directory.
set -euo pipefail

log() { printf 'compose-orchestrator: %s\n' "$*" >&2; }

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
args=()
for arg in "$@"; do args+=("${arg//@UTC@/$utc}"); done
exec "${args[@]}"
