#!/usr/bin/env bash
# An outsider on a running compose demo's network: a container that is none of
# the run's roles tries to join the orchestrator's router and to subscribe to
# and publish on the run's keys (docker/outsider_probe.py: plain TCP; TLS
# trusting the run's CA certificate without a client certificate; with a
# certificate named "plant" from a CA of its own; trusting only that CA).
# compose-demo.sh runs it while the run is under way (OUTSIDER=1, the default).
#
#   docker/compose-outsider.sh [PROJECT]     # default $COMPOSE_PROJECT_NAME, else rrmpc
#
# Exit 0: every attempt refused, and the positive control (a session with the
# run's own attacker credentials, read from the secrets volume as a thief
# would) connected and saw the run's tx packets, so the router was up and the
# probe could tell. Exit 1: an outsider session opened (each attempt's line
# says what it saw and put). Exit 3: inconclusive (no running orchestrator, or
# the control saw nothing: the run ended before the probe was done). Exit 2:
# bad use.
#
#   CONTROL=0    skip the positive control
#   OBSERVE_S=s  how long an opened session listens and publishes (default 2)
#   CONTROL_WAIT_S=s  how long the control waits for the run's first tx packet (default 60)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
project="${1:-${COMPOSE_PROJECT_NAME:-rrmpc}}"
log() { printf '[compose-outsider] %s\n' "$*" >&2; }

orch="$(docker ps -q --filter "label=com.docker.compose.project=$project" \
                    --filter "label=com.docker.compose.service=orchestrator")"
[[ -n "$orch" ]] || { log "no running orchestrator of compose project $project"; exit 3; }
network="$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}' "$orch" | awk '{print $1}')"
# The orchestrator's command: rrmpc run SCENARIO ... --run-id ID ... --listen tcp/0.0.0.0:PORT
mapfile -t cmd < <(docker inspect -f '{{range .Config.Cmd}}{{println .}}{{end}}' "$orch")
run_id= port= scenario=
for i in "${!cmd[@]}"; do
    case "${cmd[$i]}" in
        --run-id) run_id="${cmd[$((i + 1))]}" ;;
        --listen) port="${cmd[$((i + 1))]##*:}" ;;
        run) [[ -z "$scenario" ]] && scenario="${cmd[$((i + 1))]}" ;;
    esac
done
[[ -n "$run_id" && -n "$port" ]] || { log "cannot read --run-id and --listen from the orchestrator's command"; exit 2; }
# A fresh run id per start (compose-orchestrator puts a token for @RUN@): the
# one this run got is in the secrets volume.
if [[ "$run_id" == *@* ]]; then
    run_id="$(docker exec "$orch" cat /secrets/run-id 2>/dev/null || true)"
    [[ -n "$run_id" ]] || { log "the orchestrator has no /secrets/run-id (yet)"; exit 3; }
fi
# The run's CA certificate is public (the CA's private key is never written);
# an outsider is assumed to have it.
ca="$(docker exec "$orch" cat /secrets/ca.pem 2>/dev/null || true)"
[[ -n "$ca" ]] || log "the orchestrator has no /secrets/ca.pem (yet); the run-CA attempts trust nothing"

volume="$(docker inspect -f '{{range .Mounts}}{{if eq .Destination "/secrets"}}{{.Name}}{{end}}{{end}}' "$orch")"
probe=(docker run --rm -i --network "$network" --label "rrmpc.outsider-probe=$project"
       -e "ROUTER=orchestrator:$port" -e "RUN_ID=$run_id" -e "SCENARIO=$scenario"
       -e "OBSERVE_S=${OBSERVE_S:-2}" -e "CONTROL_WAIT_S=${CONTROL_WAIT_S:-60}")
log "project $project, network $network, run id $run_id, router orchestrator:$port"
rc=0
"${probe[@]}" -e PROBE=outsider -e "RUN_CA=$ca" rrmpc:latest python - <"$here/outsider_probe.py" || rc=$?
if (( rc == 0 )) && [[ "${CONTROL:-1}" != 0 ]]; then
    [[ -n "$volume" ]] || { log "the orchestrator mounts no secrets volume at /secrets: no control"; exit 3; }
    "${probe[@]}" -e PROBE=control -v "$volume:/secrets:ro" rrmpc:latest \
        python - <"$here/outsider_probe.py" || rc=$?
fi
case "$rc" in
    0) if [[ "${CONTROL:-1}" != 0 ]]; then
           log "ok: every outsider session refused; the control, with the run's own credentials, joined and saw tx packets"
       else log "ok: every outsider session refused (no control)"; fi ;;
    1) log "FAILED: an outsider joined the run's router" ;;
    3) log "inconclusive: the control saw no traffic (the run over or not started?)" ;;
    *) log "probe failed with code $rc" ;;
esac
exit "$rc"
