#!/usr/bin/env bash
# An outsider on a running compose demo's network: a container that is none of
# the run's roles tries to join the orchestrator's router and to subscribe to
# and publish on the run's keys (docker/outsider_probe.py: plain TCP; TLS
# trusting the run's CA certificate without a client certificate; with a
# certificate named "plant" from a CA of its own; trusting only that CA).
# compose-demo.sh runs it while the run is under way (OUTSIDER=1, the default).
# In a run across networks (docker-compose.mesh.yml) every further router r<n> is
# probed alike at the same time, from a container on its own network, with a
# control holding the credentials of a role behind that router.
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
# probe_router NETWORK HOST CONTROL_ROLE HEAR: the outsider attempts on HOST:$port from a
# container on NETWORK, then (CONTROL=1) the control with CONTROL_ROLE's credentials.
probe_router() {
    local net="$1" host="$2" role="$3" hear="$4" r=0
    local probe=(docker run --rm -i --network "$net" --label "rrmpc.outsider-probe=$project"
                 -e "ROUTER=$host:$port" -e "RUN_ID=$run_id" -e "SCENARIO=$scenario"
                 -e "OBSERVE_S=${OBSERVE_S:-2}" -e "CONTROL_WAIT_S=${CONTROL_WAIT_S:-60}")
    "${probe[@]}" -e PROBE=outsider -e "RUN_CA=$ca" rrmpc:latest python - <"$here/outsider_probe.py" || r=$?
    if (( r == 0 )) && [[ "${CONTROL:-1}" != 0 ]]; then
        [[ -n "$volume" ]] || { log "the orchestrator mounts no secrets volume at /secrets: no control"; return 3; }
        "${probe[@]}" -e PROBE=control -e "ROLE=$role" -e "HEAR=$hear" -v "$volume:/secrets:ro" rrmpc:latest \
            python - <"$here/outsider_probe.py" || r=$?
    fi
    return "$r"
}

log "project $project, network $network, run id $run_id, router orchestrator:$port"
pids=()
probe_router "$network" orchestrator attacker tx &
pids+=($!)
# A run across networks: every further router (services r1, r2, ...) is probed alike and at
# the same time, from its own network (the outsider sits beside that network's roles); its
# control uses the credentials of a role behind it (the config naming it) and hears the clock.
routers=0
for rid in $(docker ps -q --filter "label=com.docker.compose.project=$project"); do
    svc="$(docker inspect -f '{{index .Config.Labels "com.docker.compose.service"}}' "$rid")"
    [[ "$svc" =~ ^r[0-9]+$ ]] || continue
    net="$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{end}}' "$rid" | tr ' ' '\n' \
           | grep -v -e '_backbone$' -e '^$' | head -1)"
    stem="$(docker exec "$orch" sh -c "grep -l '/$svc:' /secrets/*.json5" 2>/dev/null \
            | xargs -r -n1 basename | grep -v '^router_' | head -1 || true)"
    stem="${stem%.json5}"
    if [[ -z "$net" || -z "$stem" ]]; then log "router $svc: cannot tell its network or a role behind it"; exit 3; fi
    log "router $svc:$port on network $net, control role ${stem//_//}"
    probe_router "$net" "$svc" "${stem//_//}" clock &
    pids+=($!)
    routers=$((routers + 1))
done
rc=0
for pid in "${pids[@]}"; do
    r=0; wait "$pid" || r=$?
    # an outsider that got in (1) outweighs an inconclusive control (3), which outweighs a pass
    if (( r == 1 )) || { (( r != 0 )) && (( rc != 1 )); }; then rc=$r; fi
done
(( routers == 0 )) || log "probed $routers further router(s) alike, at the same time"
case "$rc" in
    0) if [[ "${CONTROL:-1}" != 0 ]]; then
           log "ok: every outsider session refused; the control, with the run's own credentials, joined and heard the run"
       else log "ok: every outsider session refused (no control)"; fi ;;
    1) log "FAILED: an outsider joined the run's router" ;;
    3) log "inconclusive: the control saw no traffic (the run over or not started?)" ;;
    *) log "probe failed with code $rc" ;;
esac
exit "$rc"
