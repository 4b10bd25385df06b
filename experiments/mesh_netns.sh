#!/usr/bin/env bash
# Across networks for real: three Linux network namespaces, one Zenoh router each, linked by
# veth pairs (no Docker). The orchestrator (network 0's router, the plant, the attacker proxy and
# controller 3) runs in rrmesh0; network 1's router and controllers 1 and 4 in rrmesh1; network
# 2's router and controller 2 in rrmesh2 (`rrmpc run --mesh 3 --mesh-hosts ... --mesh-netns ...`).
# A role reaches only its own namespace's router; the routers reach each other over the veths.
#
#        rrmesh0 (network 0)                rrmesh1 (network 1)
#   ┌───────────────────────────┐ veth ┌───────────────────────────┐
#   │ rrmpc run: router 0       │◀────▶│ router/1, veh 1, veh 4    │
#   │ plant, attacker, veh 3    │      │ rrm1a 192.0.2.202/30      │
#   │ rrm0a 192.0.2.201/30      │      │ rrm1b 192.0.2.209/30      │
#   │ rrm0b 192.0.2.205/30      │      └─────────────▲─────────────┘
#   └─────────────▲─────────────┘                    │ veth
#                 │ veth     rrmesh2 (network 2)     │
#                 │      ┌───────────────────────────┴┐
#                 └─────▶│ router/2, veh 2            │
#                        │ rrm2a 192.0.2.206/30       │
#                        │ rrm2b 192.0.2.210/30       │
#                        └────────────────────────────┘
#
# Each router listens on one address of its namespace (network 0: .201, 1: .202, 2: .206); a /32
# route sends what is for a router not on a direct link over the link between the two namespaces
# (rrmesh1 -> .206 via .210; rrmesh2 -> .201 via .205 and -> .202 via .209), so every pair of
# routers talks over its own veth. Addresses: the documentation range only, three /30s of
# 192.0.2.200/28 inside the namespaces; the root namespace (eth0 192.0.2.2/24 and its gateway
# 192.0.2.1 on this kind of machine) is not touched, and the script refuses to start if any of
# the addresses is already an address or a gateway of the machine (as real_link_jamming.sh).
# The namespaces (and with them every veth) are removed on every exit path: normal end, error,
# SIGINT/SIGTERM; a SIGKILLed run's are removed by the next run.
#
# Runs, one after the other: the single-router reference (lockstep, loopback), the same over the
# namespaces (lockstep; its trajectory.npz must be bit-identical), and a realtime run over the
# namespaces for the latency figures. Writes OUT_DIR/summary.json (and prints it). Needs root.
#
# usage: experiments/mesh_netns.sh [OUT_DIR]   (default runs/mesh-netns; must not exist)
# environment: STEPS (30, lockstep), RT_STEPS (100, realtime), TOPOLOGY (full | line), LINK_DELAY
#   (e.g. 1ms: a netem delay on every veth end, both directions; default none), RUN_TIMEOUT_S (300)
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY="$ROOT/.venv/bin/python"
RRMPC="$ROOT/.venv/bin/rrmpc"
OUT=$(realpath -m "${1:-$ROOT/runs/mesh-netns}")
STEPS=${STEPS:-30}
RT_STEPS=${RT_STEPS:-100}
TOPOLOGY=${TOPOLOGY:-full}
LINK_DELAY=${LINK_DELAY:-}
RUN_TIMEOUT_S=${RUN_TIMEOUT_S:-300}

NS=(rrmesh0 rrmesh1 rrmesh2)
# link: "nsA ifA addrA nsB ifB addrB" (each a /30)
LINKS=("0 rrm0a 192.0.2.201 1 rrm1a 192.0.2.202"
       "0 rrm0b 192.0.2.205 2 rrm2a 192.0.2.206"
       "1 rrm1b 192.0.2.209 2 rrm2b 192.0.2.210")
HOSTS=192.0.2.201,192.0.2.202,192.0.2.206
PREFIX=30

die() { echo "mesh_netns: error: $*" >&2; exit 2; }
log() { echo "[mesh $(date +%H:%M:%S)] $*" >&2; }

[ "$(id -u)" -eq 0 ] || die "needs root (ip netns)"
command -v ip >/dev/null || die "needs iproute2 (ip)"
[ -z "$LINK_DELAY" ] || command -v tc >/dev/null || die "LINK_DELAY needs tc"
[ -x "$RRMPC" ] && [ -x "$PY" ] || die "no venv at $ROOT/.venv: run make first"
[ -e "$OUT" ] && die "$OUT exists: remove it or pass another directory"
case "$TOPOLOGY" in full|line) ;; *) die "TOPOLOGY must be full or line, got '$TOPOLOGY'";; esac
for v in STEPS RT_STEPS RUN_TIMEOUT_S; do
  case "${!v}" in ''|*[!0-9]*) die "$v must be a positive integer, got '${!v}'";; esac
done
for l in "${LINKS[@]}"; do
  read -r _ _ a _ _ b <<<"$l"
  for x in "$a" "$b"; do
    if ip -4 -o addr show | grep -qw "inet $x"; then die "$x is already an address of this machine"; fi
    if ip -4 route show | grep -qw "via $x"; then die "$x is a gateway of this machine"; fi
  done
done

# ---------------------------------------------------------------------------- cleanup
CREATED=0
RUN_PID=""
cleanup() {
  local rc=$? i
  trap - EXIT INT TERM
  if [ -n "$RUN_PID" ] && kill -0 "$RUN_PID" 2>/dev/null; then  # the orchestrator stops its roles
    kill -INT "$RUN_PID" 2>/dev/null || true
    for ((i = 0; i < 100; i++)); do kill -0 "$RUN_PID" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$RUN_PID" 2>/dev/null || true
  fi
  wait 2>/dev/null || true
  if [ "$CREATED" -eq 1 ]; then
    for ns in "${NS[@]}"; do ip netns del "$ns" 2>/dev/null || true; done  # takes every veth with it
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# ---------------------------------------------------------------------------- the networks
setup() {
  local ns l na ia a nb ib b
  for ns in "${NS[@]}"; do  # left by a SIGKILLed run of this script: the names are its own
    if ip netns list | grep -qw "$ns"; then log "removing stale namespace $ns"; ip netns del "$ns"; fi
  done
  CREATED=1
  for ns in "${NS[@]}"; do ip netns add "$ns"; ip -n "$ns" link set lo up; done
  for l in "${LINKS[@]}"; do
    read -r na ia a nb ib b <<<"$l"
    ip link add "$ia" netns "${NS[$na]}" type veth peer name "$ib" netns "${NS[$nb]}"
    ip -n "${NS[$na]}" addr add "$a/$PREFIX" dev "$ia"
    ip -n "${NS[$nb]}" addr add "$b/$PREFIX" dev "$ib"
    ip -n "${NS[$na]}" link set "$ia" up
    ip -n "${NS[$nb]}" link set "$ib" up
    if [ -n "$LINK_DELAY" ]; then
      ip netns exec "${NS[$na]}" tc qdisc add dev "$ia" root netem delay "$LINK_DELAY" 2>/dev/null \
        && ip netns exec "${NS[$nb]}" tc qdisc add dev "$ib" root netem delay "$LINK_DELAY" 2>/dev/null \
        || die "LINK_DELAY=$LINK_DELAY: no netem qdisc on this machine (kernel module sch_netem) or a bad delay"
    fi
  done
  ip -n rrmesh1 route add 192.0.2.206/32 via 192.0.2.210
  ip -n rrmesh2 route add 192.0.2.201/32 via 192.0.2.205
  ip -n rrmesh2 route add 192.0.2.202/32 via 192.0.2.209
  # Every router address reached from every namespace over the right veth.
  local want=("rrmesh1 192.0.2.201 rrm1a" "rrmesh1 192.0.2.206 rrm1b" "rrmesh2 192.0.2.201 rrm2a"
              "rrmesh2 192.0.2.202 rrm2b" "rrmesh0 192.0.2.202 rrm0a" "rrmesh0 192.0.2.206 rrm0b")
  for w in "${want[@]}"; do
    read -r ns a ia <<<"$w"
    ip -n "$ns" -4 route get "$a" | grep -qw "dev $ia" || die "$ns does not reach $a over $ia"
  done
}

run() {  # run NAME [ip netns exec NS] rrmpc run ARGS...: one run, in the background so a signal can stop it
  local name=$1; shift
  log "run $name: $*"
  "$@" >"$OUT/$name.stdout" 2>"$OUT/$name.stderr" &
  RUN_PID=$!
  local rc=0
  wait "$RUN_PID" || rc=$?
  RUN_PID=""
  [ "$rc" -eq 0 ] || { tail -n 3 "$OUT/$name.stderr" >&2; die "run $name exited with code $rc"; }
}

mkdir -p "$OUT"
setup
MESH=(--mesh 3 --mesh-topology "$TOPOLOGY" --mesh-hosts "$HOSTS" --mesh-netns rrmesh1,rrmesh2)
run single timeout "$RUN_TIMEOUT_S" "$RRMPC" run fleet-thesis --steps "$STEPS" --out "$OUT/single" --no-figures \
  --quiet
run netns-lockstep ip netns exec rrmesh0 timeout "$RUN_TIMEOUT_S" "$RRMPC" run fleet-thesis --steps "$STEPS" \
  --out "$OUT/netns-lockstep" --no-figures --quiet "${MESH[@]}"
run netns-realtime ip netns exec rrmesh0 timeout "$RUN_TIMEOUT_S" "$RRMPC" run fleet-thesis --clock realtime \
  --steps "$RT_STEPS" --out "$OUT/netns-realtime" --no-figures --quiet "${MESH[@]}"

"$PY" - "$OUT" "$TOPOLOGY" "${LINK_DELAY:-none}" <<'PYEOF'
import json, sys
from pathlib import Path
import numpy as np
out, topology, delay = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
a, b = np.load(out / "single" / "trajectory.npz"), np.load(out / "netns-lockstep" / "trajectory.npz")
identical = sorted(a.files) == sorted(b.files) and all(
    np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a.files)
summary = {"topology": topology, "link_delay": delay, "lockstep_bit_identical": identical}
for name in ("netns-lockstep", "netns-realtime"):
    m = json.loads((out / name / "metrics.json").read_text())
    man = json.loads((out / name / "manifest.json").read_text())
    mesh = m["mesh"]
    own = {}
    for role, entry in man["roles"].items():
        behind = [int(n) for n, s in mesh["sessions"].items() for link in s["links"] if link["zid"] == entry["zid"]]
        if role != "orchestrator":
            own[role] = {"network": mesh["networks"][role], "linked_to": behind}
    summary[name] = {"endpoints": man["mesh"]["endpoints"], "netns": mesh.get("netns"), "roles": own,
                     "each_role_only_its_own_router": all(v["linked_to"] == [v["network"]] for v in own.values()),
                     "latency_ms": mesh["latency_ms"],
                     **{k: m.get(k) for k in ("complete", "deadline_misses", "deadline_loops", "clock_overruns",
                                              "realtime_degraded", "late_packets")}}
(out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
print(json.dumps({k: v for k, v in summary.items() if not isinstance(v, dict)}))
for name in ("netns-lockstep", "netns-realtime"):
    s = summary[name]
    print(name, "each role only its own router:", s["each_role_only_its_own_router"],
          {g: {h: (v["p50"], v["p99"]) for h, v in s["latency_ms"][g].items()} for g in ("hop", "path")})
sys.exit(0 if identical and all(summary[n]["each_role_only_its_own_router"] for n in ("netns-lockstep",
                                                                                      "netns-realtime")) else 1)
PYEOF
log "done: $OUT/summary.json"
