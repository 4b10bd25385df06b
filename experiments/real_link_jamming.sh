#!/usr/bin/env bash
# Real-link jamming: the controller->actuator path crosses a real veth link whose egress a
# jammer disturbs in bursts: JAM_MODE=tbf throttles it (a tbf qdisc: packets queue, then are
# dropped once they wait longer than JAM_LATENCY), JAM_MODE=drop loses every packet (a u32
# filter matching everything steers it to a class whose pfifo holds 0 packets; this kernel
# has no tc actions, so 'action drop' itself is refused). No attack rule is active (auv-nominal) and the attacker
# proxy forwards everything, so every torque packet that misses its deadline was lost or
# delayed by the link. The receivers' DoS detection (Remark 2: a packet stamped k did not
# arrive by its deadline) is the same code that handles the proxy's drops.
#
#   root namespace                                   netns rrjam-ctl
#   ┌───────────────────────────────────────┐        ┌──────────────────────────┐
#   │ rrmpc run (router 192.0.2.201:7447)   │  veth  │ role controller/auv      │
#   │ roles plant, attacker (clients)       │◀──────▶│ (client of the router)   │
#   │ rrj0 192.0.2.201/30                   │        │ rrj1 192.0.2.202/30      │
#   └───────────────────────────────────────┘        │ jammer on rrj1 egress    │
#                                                    └──────────────────────────┘
# Addresses: only the documentation range 192.0.2.0/24, as a /30 of its own. Not .1/.2 in a
# /24: on this kind of machine eth0 itself is 192.0.2.2/24 with its default gateway at
# 192.0.2.1, so putting 192.0.2.1 on rrj0 would make the gateway's address local (cutting the
# machine off) and the namespace's ARP from 192.0.2.2 would be dropped as a local source. The
# /30 route is more specific than eth0's /24, so traffic to it stays on the veth pair; the
# script refuses to start if either address is already in use or is a route's gateway.
#
# Transport (TRANSPORT): tcp, the product's default, mutual TLS over TCP (the roles read their
# credentials from the run's secrets directory); or udp, every role a client of the router's
# udp/ endpoint. TLS needs a stream, so a UDP run is started with --no-tls ([security]
# tls = false): no TLS or access control, the packets still carry their MACs (each role gets
# its key ring with --keys). Over TCP a lost segment is retransmitted, so a jam delays the
# torque packets (they arrive late, all at once); over UDP the realtime data keys are best
# effort and a datagram lost is a packet lost.
#
# Runs (sequentially, realtime clock, delta = 0.1 s): a control run without jamming for each
# method in CONTROL_METHODS, then REPEATS jammed runs for each method in METHODS; jammed run r
# (1..REPEATS) starts its first burst JAM_WARMUP_S + (r-1) JAM_PHASE_S seconds after the first
# step, so the bursts fall on other steps in every run. Needs root (ip netns, tc).
#
# usage: experiments/real_link_jamming.sh [OUT_DIR]      (default runs/jam-demo; must not exist)
# environment: STEPS (300), METHODS ("proposed standard"), CONTROL_METHODS ("proposed standard"),
#   REPEATS (1), TRANSPORT (tcp|udp, tcp), JAM_MODE (tbf|drop, tbf), JAM_PHASE_S (0.37), JAM_ON_S (0.5), JAM_OFF_S (1.5), JAM_WARMUP_S (2.0), JAM_RATE (8kbit), JAM_BURST (1600),
#   JAM_LATENCY (20ms), RUN_TIMEOUT_S (steps*0.1 + 90), JAM_HOST_IP (192.0.2.201),
#   JAM_NS_IP (192.0.2.202), JAM_PREFIX (30)
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PY="$ROOT/.venv/bin/python"
RRMPC="$ROOT/.venv/bin/rrmpc"
OUT=$(realpath -m "${1:-$ROOT/runs/jam-demo}")
STEPS=${STEPS:-300}
METHODS=${METHODS:-"proposed standard"}
CONTROL_METHODS=${CONTROL_METHODS:-"proposed standard"}
REPEATS=${REPEATS:-1}
TRANSPORT=${TRANSPORT:-tcp}
JAM_MODE=${JAM_MODE:-tbf}
JAM_PHASE_S=${JAM_PHASE_S:-0.37}
JAM_ON_S=${JAM_ON_S:-0.5}
JAM_OFF_S=${JAM_OFF_S:-1.5}
JAM_WARMUP_S=${JAM_WARMUP_S:-2.0}
JAM_RATE=${JAM_RATE:-8kbit}
JAM_BURST=${JAM_BURST:-1600}
JAM_LATENCY=${JAM_LATENCY:-20ms}
DELTA_S=0.1  # auv-nominal's sample period: the realtime clock ticks every 0.1 s
RUN_TIMEOUT_S=${RUN_TIMEOUT_S:-$(awk -v n="$STEPS" -v d="$DELTA_S" 'BEGIN{printf "%d", n*d + 90}')}

NS=rrjam-ctl
HOST_IF=rrj0
NS_IF=rrj1
HOST_IP=${JAM_HOST_IP:-192.0.2.201}   # documentation range (RFC 5737) only
NS_IP=${JAM_NS_IP:-192.0.2.202}
PREFIX=${JAM_PREFIX:-30}
PORT=7447
ENDPOINT="$TRANSPORT/$HOST_IP:$PORT"

die() { echo "real_link_jamming: error: $*" >&2; exit 2; }
log() { echo "[jam $(date +%H:%M:%S)] $*" >&2; }
now() { date +%s.%N; }

[ "$(id -u)" -eq 0 ] || die "needs root (ip netns, tc)"
command -v ip >/dev/null && command -v tc >/dev/null || die "needs iproute2 (ip, tc)"
[ -x "$RRMPC" ] && [ -x "$PY" ] || die "no venv at $ROOT/.venv: run 'make jam-demo' (or make test) first"
[ -e "$OUT" ] && die "$OUT exists: remove it or pass another directory"
case "$STEPS" in ''|*[!0-9]*) die "STEPS must be a positive integer, got '$STEPS'";; esac
[ "$STEPS" -ge 30 ] || die "STEPS must be >= 30, got $STEPS"
case "$REPEATS" in ''|*[!0-9]*|0) die "REPEATS must be a positive integer, got '$REPEATS'";; esac
case "$TRANSPORT" in tcp|udp) ;; *) die "TRANSPORT must be tcp or udp, got '$TRANSPORT'";; esac
case "$JAM_MODE" in tbf|drop) ;; *) die "JAM_MODE must be tbf or drop, got '$JAM_MODE'";; esac
for a in "$HOST_IP" "$NS_IP"; do
  [[ "$a" =~ ^192\.0\.2\.([0-9]{1,3})$ ]] && [ "${BASH_REMATCH[1]}" -le 254 ] && [ "${BASH_REMATCH[1]}" -ge 1 ] \
    || die "address $a is not in the documentation range 192.0.2.0/24"
  # Taken already (e.g. eth0's own 192.0.2.2) or a gateway (192.0.2.1): using it would break the machine.
  if ip -4 -o addr show | grep -qw "inet $a"; then die "$a is already an address of this machine: set JAM_HOST_IP/JAM_NS_IP"; fi
  if ip -4 route show | grep -qw "via $a"; then die "$a is a gateway of this machine: set JAM_HOST_IP/JAM_NS_IP"; fi
done

# ---------------------------------------------------------------------------- cleanup
PIDS=()          # every process this script started (orchestrator, roles, jammer)
ORCH_PID=""      # the running orchestrator (its timeout wrapper)
NETNS_CREATED=0

# The jammer's qdisc: tbf, or the drop jammer's htb (with its classes, pfifo and filter).
jam_off() { ip netns exec "$NS" tc qdisc del dev "$NS_IF" root 2>/dev/null || true; }

stop_pid() {  # stop_pid PID [grace seconds] [signal]: signal (TERM), wait, KILL; only our own children
  local pid=$1 grace=${2:-5} sig=${3:-TERM} i
  kill -0 "$pid" 2>/dev/null || return 0
  kill "-$sig" "$pid" 2>/dev/null || true
  for ((i = 0; i < grace * 10; i++)); do kill -0 "$pid" 2>/dev/null || return 0; sleep 0.1; done
  kill -KILL "$pid" 2>/dev/null || true
}

cleanup() {
  local rc=$? pid
  trap - EXIT INT TERM
  # The orchestrator first (SIGINT, relayed by timeout): it stops the roles and keeps its recording.
  [ -z "$ORCH_PID" ] || stop_pid "$ORCH_PID" 10 INT
  for pid in "${PIDS[@]}"; do stop_pid "$pid" 3; done
  wait 2>/dev/null || true
  if [ "$NETNS_CREATED" -eq 1 ]; then
    jam_off
    ip netns del "$NS" 2>/dev/null || true      # takes rrj1, and with it its peer rrj0
    ip link del "$HOST_IF" 2>/dev/null || true  # in case the namespace was already gone
  fi
  exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# ---------------------------------------------------------------------------- the link
setup_link() {
  # A namespace or link of that name left by an earlier run of this script that was killed
  # with SIGKILL (no trap): the names are this script's own, so it removes them.
  if ip netns list | grep -qw "$NS"; then log "removing stale namespace $NS"; ip netns del "$NS"; fi
  if ip link show "$HOST_IF" >/dev/null 2>&1; then log "removing stale link $HOST_IF"; ip link del "$HOST_IF"; fi
  ip netns add "$NS"
  NETNS_CREATED=1
  ip link add "$HOST_IF" type veth peer name "$NS_IF"
  ip link set "$NS_IF" netns "$NS"
  ip addr add "$HOST_IP/$PREFIX" dev "$HOST_IF"
  ip link set "$HOST_IF" up
  ip netns exec "$NS" ip link set lo up
  ip netns exec "$NS" ip addr add "$NS_IP/$PREFIX" dev "$NS_IF"
  ip netns exec "$NS" ip link set "$NS_IF" up
  [ "$(ip -4 route get "$NS_IP" | grep -o 'dev [^ ]*')" = "dev $HOST_IF" ] \
    || die "$NS_IP is not routed over $HOST_IF: $(ip -4 route get "$NS_IP" | head -n 1)"
  # A TCP round trip over the veth pair (no ping on this machine): listen on the host side,
  # connect from the namespace.
  "$PY" - "$HOST_IP" "$NS" <<'PYEOF' || die "no TCP connection over the veth pair $HOST_IF <-> $NS_IF"
import socket, subprocess, sys
host, ns = sys.argv[1], sys.argv[2]
with socket.create_server((host, 0)) as srv:
    srv.settimeout(10)
    port = srv.getsockname()[1]
    client = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c",
        f"import socket; socket.create_connection(({host!r}, {port}), timeout=5).sendall(b'rrjam')"])
    conn, _ = srv.accept()
    with conn:
        conn.settimeout(5)
        ok = conn.recv(16) == b"rrjam"
    sys.exit(0 if client.wait(timeout=10) == 0 and ok else 1)
PYEOF
}

# ---------------------------------------------------------------------------- one run
steps_recorded() { grep -c '"event": "step"' "$1/events.jsonl" 2>/dev/null || true; }

drop_setup() {  # the drop jammer's standing qdisc: htb, default class 1:1 passes, class 1:2 drops all
  local t="ip netns exec $NS tc"
  $t qdisc replace dev "$NS_IF" root handle 1: htb default 1 r2q 1000 &&
    $t class add dev "$NS_IF" parent 1: classid 1:1 htb rate 1gbit &&
    $t class add dev "$NS_IF" parent 1: classid 1:2 htb rate 1gbit &&
    $t qdisc add dev "$NS_IF" parent 1:2 handle 20: pfifo limit 0
}

drop_dropped() {  # packets the drop class has dropped so far (cumulative)
  ip netns exec "$NS" tc -s qdisc show dev "$NS_IF" parent 1:2 | awk '/Sent/ { gsub(/[(,]/, "", $7); print $7 }'
}

qdisc_stats() {  # the tbf's counters for this burst: what it sent, dropped, still held
  ip netns exec "$NS" tc -s qdisc show dev "$NS_IF" root | awk '
    /Sent/ { sent = $4; gsub(/[(,]/, "", $7); dropped = $7; gsub(/,/, "", $9); over = $9 }
    /backlog/ { held = $3; sub(/p$/, "", held) }
    END { printf "sent_pkts=%s dropped_pkts=%s overlimits=%s backlog_pkts=%s", sent, dropped, over, held }'
}

hold() {  # hold SECONDS DIR LOG: sleep exactly that long, logging every 0.5 s how many steps are recorded
  local s t=""
  sleep "$1" & s=$!
  while kill -0 "$s" 2>/dev/null; do
    echo "$(now) sample $(steps_recorded "$2")" >>"$3"
    sleep 0.5 & t=$!
    wait -n "$s" "$t" || true
  done
  [ -z "$t" ] || kill "$t" 2>/dev/null || true
  wait "$s" "$t" 2>/dev/null || true
}

jam_on_cmd() {  # start a burst
  if [ "$JAM_MODE" = drop ]; then
    ip netns exec "$NS" tc filter add dev "$NS_IF" parent 1: protocol all pref 1 u32 match u32 0 0 classid 1:2
  else
    ip netns exec "$NS" tc qdisc replace dev "$NS_IF" root tbf rate "$JAM_RATE" burst "$JAM_BURST" latency "$JAM_LATENCY"
  fi
}

jammer() {  # jammer RUN_DIR ORCH_PID on|off WARMUP_S: toggles the jam on rrj1 in bursts, logs ground truth
  local dir=$1 orch=$2 mode=$3 warmup=$4 logf="$1/jamming.log" i k stop_at cycles stats d0 d1
  {
    if [ "$JAM_MODE" = drop ]; then
      echo "# real-link jammer: drop on $NS/$NS_IF egress (controller -> router), transport $TRANSPORT"
      echo "# standing: tc qdisc replace dev $NS_IF root handle 1: htb default 1; class 1:1 passes; class 1:2 pfifo limit 0"
      echo "# on:  tc filter add dev $NS_IF parent 1: protocol all pref 1 u32 match u32 0 0 classid 1:2"
      echo "# off: tc filter del dev $NS_IF parent 1: pref 1"
    else
      echo "# real-link jammer: tbf on $NS/$NS_IF egress (controller -> router), transport $TRANSPORT"
      echo "# on:  tc qdisc replace dev $NS_IF root tbf rate $JAM_RATE burst $JAM_BURST latency $JAM_LATENCY"
      echo "# off: tc qdisc del dev $NS_IF root"
    fi
    echo "# mode=$mode jam_mode=$JAM_MODE transport=$TRANSPORT edges=auv/ca on_s=$JAM_ON_S off_s=$JAM_OFF_S warmup_s=$warmup delta_s=$DELTA_S steps=$STEPS"
    echo "# columns: wall_time_s (epoch; on/off: after tc returned) event steps_recorded_so_far [counters of the burst]"
    echo "# (sample lines, every 0.5 s: the steps recorded by then; they date the run's clock t0)"
  } >"$logf"
  # The run starts ticking once every role is ready (a few seconds: imports, NLP set-up).
  while [ "$(steps_recorded "$dir")" -lt 1 ]; do
    kill -0 "$orch" 2>/dev/null || return 0
    sleep 0.02
  done
  echo "$(now) first_step $(steps_recorded "$dir")" >>"$logf"
  if [ "$mode" != on ]; then  # the control run: the same clock samples, no jamming
    while kill -0 "$orch" 2>/dev/null && [ "$(steps_recorded "$dir")" -lt "$STEPS" ]; do hold 1 "$dir" "$logf"; done
    return 0
  fi
  if [ "$JAM_MODE" = drop ] && ! drop_setup 2>>"$logf"; then
    echo "$(now) error tc_setup_failed" >>"$logf"; log "jammer: tc failed (see $logf)"; return 0
  fi
  hold "$warmup" "$dir" "$logf"
  stop_at=$((STEPS - 15))  # leave the last 1.5 s unjammed
  cycles=$(awk -v n="$STEPS" -v d="$DELTA_S" -v a="$JAM_ON_S" -v b="$JAM_OFF_S" 'BEGIN{printf "%d", n*d/(a+b) + 1}')
  for ((i = 0; i < cycles; i++)); do
    kill -0 "$orch" 2>/dev/null || break
    k=$(steps_recorded "$dir"); [ "$k" -lt "$stop_at" ] || break
    [ "$JAM_MODE" = drop ] && d0=$(drop_dropped)
    if ! jam_on_cmd 2>>"$logf"; then
      echo "$(now) error tc_on_failed" >>"$logf"; log "jammer: tc failed (see $logf)"; break
    fi
    echo "$(now) on $k" >>"$logf"
    hold "$JAM_ON_S" "$dir" "$logf"
    if [ "$JAM_MODE" = drop ]; then
      ip netns exec "$NS" tc filter del dev "$NS_IF" parent 1: pref 1
      d1=$(drop_dropped)
      echo "$(now) off $(steps_recorded "$dir") dropped_pkts=$((d1 - d0))" >>"$logf"
    else
      stats=$(qdisc_stats)
      ip netns exec "$NS" tc qdisc del dev "$NS_IF" root  # purges whatever tbf still queued
      echo "$(now) off $(steps_recorded "$dir") $stats" >>"$logf"
    fi
    hold "$JAM_OFF_S" "$dir" "$logf"
  done
  echo "$(now) done $(steps_recorded "$dir")" >>"$logf"
}

role_args() {  # role_args DIR ROLE: how a role joins over this transport
  local dir=$1 stem=${2//\//_}
  if [ "$TRANSPORT" = tcp ]; then  # mutual TLS: the role's Zenoh config (tls/ endpoint, certificate) and key ring
    echo "--run-id $RID --zenoh-config $dir/secrets/$stem.json5 --keys $dir/secrets/$stem.keys.json"
  else                             # plain UDP: the endpoint and the key ring (MACs)
    echo "--run-id $RID --mode client --connect $ENDPOINT --keys $dir/secrets/$stem.keys.json"
  fi
}

run_one() {  # run_one NAME METHOD on|off [WARMUP_S]
  local name=$1 method=$2 mode=$3 warmup=${4:-$JAM_WARMUP_S} dir="$OUT/$1" orch plant attacker ctrl jam rc=0 i
  local -a tls_flag=()
  RID=$name
  [ "$TRANSPORT" = tcp ] || tls_flag=(--no-tls)
  mkdir -p "$dir/logs"
  log "$name: method $method, jamming $mode ($JAM_MODE, warm-up ${warmup} s), $TRANSPORT, $STEPS steps"
  # Every process of this run checks the run's nonce (a role joins only the run it was started for).
  RRMPC_RUN_NONCE=$("$PY" -c 'import secrets; print(secrets.token_hex(16))')
  export RRMPC_RUN_NONCE
  timeout --signal=INT --kill-after=15 "$RUN_TIMEOUT_S" \
    "$RRMPC" run auv-nominal --clock realtime --method "$method" --launch external --run-id "$RID" "${tls_flag[@]}" \
    --listen "$ENDPOINT" --out "$dir" --steps "$STEPS" --quiet >"$dir/logs/orchestrator-cli.log" 2>&1 &
  orch=$!; PIDS+=("$orch"); ORCH_PID=$orch
  for ((i = 0; i < 300; i++)); do  # the embedded router listens (and the key rings are written) first
    if [ "$TRANSPORT" = tcp ]; then ss -Hltn "src $HOST_IP:$PORT" 2>/dev/null | grep -q . && break
    else ss -Hlun "src $HOST_IP:$PORT" 2>/dev/null | grep -q . && [ -e "$dir/secrets/controller_auv.keys.json" ] && break
    fi
    kill -0 "$orch" 2>/dev/null || break
    sleep 0.1
  done
  # shellcheck disable=SC2046  # role_args is a list of words without blanks
  "$PY" -m rrmpc.orchestrator.role --role plant $(role_args "$dir" plant) >"$dir/logs/plant.log" 2>&1 &
  plant=$!; PIDS+=("$plant")
  # shellcheck disable=SC2046
  "$PY" -m rrmpc.orchestrator.role --role attacker $(role_args "$dir" attacker) >"$dir/logs/attacker.log" 2>&1 &
  attacker=$!; PIDS+=("$attacker")
  # shellcheck disable=SC2046
  ip netns exec "$NS" "$PY" -m rrmpc.orchestrator.role --role controller/auv $(role_args "$dir" controller/auv) \
    >"$dir/logs/controller_auv.log" 2>&1 &
  ctrl=$!; PIDS+=("$ctrl")
  jammer "$dir" "$orch" "$mode" "$warmup" &
  jam=$!; PIDS+=("$jam")
  # The orchestrator notices a role that joined and then died (its liveliness token); a role
  # that fails before it joins would leave it waiting, so the script watches for that.
  # A role that ends with code 0 got the orchestrator's "stop"; any other code is a failure.
  local -A exited=()
  while kill -0 "$orch" 2>/dev/null; do
    for i in "$plant" "$attacker" "$ctrl"; do
      if [ -n "${exited[$i]:-}" ] || kill -0 "$i" 2>/dev/null; then continue; fi
      exited[$i]=0; wait "$i" 2>/dev/null || exited[$i]=$?
      if [ "${exited[$i]}" -ne 0 ]; then
        log "$name: a role (pid $i) exited with code ${exited[$i]}; stopping the run (logs in $dir/logs)"
        kill -INT "$orch" 2>/dev/null || true
      fi
    done
    sleep 0.5
  done
  wait "$orch" || rc=$?
  wait "$jam" || true
  jam_off
  for i in "$plant" "$attacker" "$ctrl"; do  # they got "stop" from the orchestrator
    local j
    for ((j = 0; j < 100; j++)); do kill -0 "$i" 2>/dev/null || break; sleep 0.1; done
    stop_pid "$i" 3
    [ -n "${exited[$i]:-}" ] || wait "$i" 2>/dev/null || true
  done
  if [ "$rc" -ne 0 ]; then
    log "$name: rrmpc exited $rc: $(tail -n 1 "$dir/logs/orchestrator-cli.log")"
  fi
  echo "$rc" >"$dir/exit_code"
}

# ---------------------------------------------------------------------------- main
cd "$ROOT"  # roles import the project from the venv's editable install (or from here)
T_START=$(date +%s)
mkdir -p "$OUT"
setup_link
log "link up: $HOST_IF $HOST_IP <-> $NS/$NS_IF $NS_IP; results in $OUT"
for m in $CONTROL_METHODS; do run_one "nojam-$m" "$m" off; done
for m in $METHODS; do
  for ((r = 1; r <= REPEATS; r++)); do
    w=$(awk -v a="$JAM_WARMUP_S" -v p="$JAM_PHASE_S" -v r="$r" 'BEGIN{printf "%.2f", a + (r - 1) * p}')
    if [ "$REPEATS" -eq 1 ]; then run_one "jam-$m" "$m" on "$w"; else run_one "$(printf 'jam-%s-%02d' "$m" "$r")" "$m" on "$w"; fi
  done
done
log "all runs done in $(( $(date +%s) - T_START )) s"

"$PY" "$ROOT/experiments/jam_summary.py" "$OUT"
