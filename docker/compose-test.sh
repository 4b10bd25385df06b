#!/usr/bin/env bash
# The compose demos end to end, as CI runs them (`make compose-test`; root and a
# Docker engine):
#
#   1. base: docker/build-base.sh makes the local debootstrap base (installing
#      debootstrap first if it is absent) and it is passed as BASE_IMAGE;
#   2. image: the wheelhouse (docker/wheelhouse.sh), then `compose build`: the
#      image is built through the compose files' build: section;
#   3. auv: docker/compose-demo.sh docker-compose.yml (auv-long-dos; the
#      outsider probe; trajectory bit-identical to the host's --in-process run);
#   4. fleet: docker/compose-demo.sh docker-compose.fleet.yml (fleet-thesis,
#      probed and compared alike); meanwhile, from the host, `compose ps` must
#      show one running container per role, and afterwards the manifest must
#      name each role's container (id) and host (its service), metrics complete;
#   5. mesh: docker/compose-demo.sh docker-compose.mesh.yml (fleet-thesis, 800 steps, over
#      three networks, a router on each; probed and compared alike: the
#      trajectory bit-identical to the host's --in-process run); meanwhile,
#      from the host, every service must be running at once and each
#      container attached to the networks the file gives it; afterwards the
#      manifest must name each role's container and host, seat each role on
#      the network the plan says (its container on that network's bridge
#      alone), show both routers linked to the orchestrator's and the
#      routers started outside it; metrics complete, every router's record handed over and
#      the latency per hop reported; then 100 realtime steps of the same file (no host
#      comparison, no probe), whose metrics must give the latency per hop from all 3 routers;
#   5b. jam: docker/compose-demo.sh docker-compose.jam.yml (auv-real-link-jam, 110 steps,
#      realtime over UDP; no outsider probe, as UDP carries no TLS or access control, and no
#      host comparison, as a realtime run is not a function of its scenario): the jammer
#      service, in the controller's network namespace, drops what the controller sends in
#      bursts; afterwards, from the host, metrics.json must score the jammed edge auv/ca with
#      precision and recall >= 0.95, attacks.json must hold every change the jammer made
#      (all applied, none failed) and the jammer's own container must have exited 0;
#   6. again: two plain `compose up --exit-code-from orchestrator` in a row
#      (RUN_ARGS="--steps 20"): each exits 0 with a new run directory of its
#      own, figures drawn (the orchestrator was not stopped early); then a
#      third with OUT fixed to one of them, which the orchestrator refuses: up
#      fails, and every role that was started exits 2 at once with one line;
#   7. generated: `rrmpc generate compose --agents 6 --topology ring`, run with
#      compose-demo.sh: trajectory bit-identical to the host's;
#   8. kill: the router dies mid-run, as in a crash: the AUV demo started
#      detached (RUN_ARGS="--steps 400"), and once its steps.jsonl holds 20
#      steps the orchestrator's container, which holds the embedded router, is
#      `docker kill`ed; every role container must exit by itself within 15 s,
#      code 3, with one line saying the orchestrator of the run is gone, and
#      nothing of the project may be left running; on the host, `rrmpc
#      summarise` rebuilds trajectory.npz and metrics.json (complete: false,
#      the steps of steps.jsonl), bit-identical to the host's --in-process run
#      over as many steps; then a plain `compose up --exit-code-from
#      orchestrator` of the same project (--steps 20), no cleanup in between,
#      exits 0 with a new run directory;
#   9. cleanup: every container, network and volume of its projects removed
#      and the dangling images its builds left; then checked: nothing left.
#
#   PARTS="auv fleet mesh jam again generated kill"  which of 3-8 to run (default all; 1, 2, 9 always)
#   OUT=runs/compose-test/<UTC time>  where the run directories go (under runs/)
#   REMOVE_IMAGES=1   also remove rrmpc:latest and the base at the end (default:
#                     kept, so the next run builds in seconds)
#
# Exit 0 when every part passed, else 1 (2: cannot run here). One line per
# step and its time; the demos' own output goes to OUT/<part>.log.
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
log() { printf '[compose-test] %s\n' "$*" >&2; }
die() { log "error: $*"; exit 2; }

parts="${PARTS:-auv fleet mesh jam again generated kill}"
for p in $parts; do
    case "$p" in
        auv | fleet | mesh | jam | again | generated | kill) ;;
        *) die "PARTS: unknown part '$p' (auv fleet mesh jam again generated kill)" ;;
    esac
done
docker info >/dev/null 2>&1 || die "no Docker engine answers (docker info)"
if docker compose version >/dev/null 2>&1; then compose_cmd=(docker compose); build_args=()
elif command -v docker-compose >/dev/null 2>&1; then compose_cmd=(docker-compose); build_args=(--force-rm)
else die "neither 'docker compose' nor 'docker-compose' is available"; fi
# --force-rm: v1's classic builder keeps the container of a failed step otherwise (v2 removes it).
[[ -x .venv/bin/rrmpc ]] || die "no .venv/bin/rrmpc (make .venv/.installed-stamp; make compose-test does it)"

stamp="$(date -u +%Y%m%dT%H%M%SZ)"
out="${OUT:-runs/compose-test/$stamp}"
[[ "$out" == runs/* ]] || die "OUT must be under runs/ (the orchestrator's bind mount), got $out"
mkdir -p "$out"
export BASE_IMAGE="rrmpc-base:bookworm"
export GIT_REVISION
GIT_REVISION="$(git rev-parse HEAD 2>/dev/null || echo unknown)"
[[ -n "$(git status --porcelain -- agents models plant attacker orchestrator scenario wire pyproject.toml docker 2>/dev/null)" ]] \
    && GIT_REVISION="$GIT_REVISION-dirty"
unset COMPOSE_FILE COMPOSE_PROJECT_NAME SCENARIO METHOD RUN_ARGS OUT   # OUT was read above; the plain ups must not see it
prefix="rrmpc-ct"   # every compose project of this script: the cleanup's and the check's filter
projects=()
failures=()
t_start=$(date +%s)
dangling_before="$(docker images -q --filter dangling=true | sort -u)"
image_before="$(docker image inspect -f '{{.Id}}' rrmpc:latest 2>/dev/null || true)"

compose() {  # compose PROJECT FILE... -- ARGS...
    local project="$1"; shift
    local files=()
    while [[ "$1" != -- ]]; do files+=(-f "$1"); shift; done
    shift
    "${compose_cmd[@]}" --project-directory "$root" -p "$project" "${files[@]}" "$@"
}
fail() { failures+=("$1"); log "FAILED: $1"; }
step_time() { echo "$(( $(date +%s) - $1 )) s"; }

cleanup() {
    local p
    for p in "${projects[@]}"; do
        # The mesh project's networks are its file's own (the others' share docker-compose.yml's).
        local f=docker-compose.yml
        [[ "$p" == "$prefix-mesh" ]] && f=docker-compose.mesh.yml
        [[ "$p" == "$prefix-jam" ]] && f=docker-compose.jam.yml
        compose "$p" "$f" -- down --remove-orphans --volumes >/dev/null 2>&1 || true
    done
    # The probe containers (docker/compose-outsider.sh) are --rm; anything labelled ours goes.
    docker ps -aq --filter "label=rrmpc.outsider-probe" | xargs -r docker rm -f >/dev/null 2>&1 || true
    local now
    now="$(docker images -q --filter dangling=true | sort -u)"
    comm -13 <(echo "$dangling_before") <(echo "$now") | xargs -r docker image rm >/dev/null 2>&1 || true
    if [[ -n "$image_before" && "$image_before" != "$(docker image inspect -f '{{.Id}}' rrmpc:latest 2>/dev/null)" ]]; then
        docker image rm "$image_before" >/dev/null 2>&1 || true   # the previous build, replaced
    fi
    if [[ "${REMOVE_IMAGES:-0}" == 1 ]]; then
        docker image rm rrmpc:latest "$BASE_IMAGE" >/dev/null 2>&1 || true
    fi
}

check_nothing_left() {
    local left=() p kind
    for p in "${projects[@]}"; do
        for kind in "ps -aq" "network ls -q" "volume ls -q"; do
            # shellcheck disable=SC2086
            [[ -z "$(docker $kind --filter "label=com.docker.compose.project=$p")" ]] || left+=("${kind%% *} of $p")
        done
    done
    [[ -z "$(docker ps -aq --filter label=rrmpc.outsider-probe)" ]] || left+=("outsider probe containers")
    local new_dangling
    new_dangling="$(comm -13 <(echo "$dangling_before") <(docker images -q --filter dangling=true | sort -u) | tr '\n' ' ')"
    [[ -z "${new_dangling// /}" ]] || left+=("dangling images $new_dangling")
    if (( ${#left[@]} )); then fail "left behind: ${left[*]}"; else log "cleanup checked: no container, network, volume or dangling image of this test is left"; fi
}
trap 'cleanup' EXIT
trap 'exit 130' INT TERM

# --- 1, 2: base and image --------------------------------------------------------
t=$(date +%s)
docker/build-base.sh
log "base $BASE_IMAGE ready in $(step_time "$t")"
t=$(date +%s)
PYTHON=.venv/bin/python docker/wheelhouse.sh
compose "$prefix-build" docker-compose.yml -- build --quiet "${build_args[@]}" orchestrator >"$out/build.log" 2>&1 \
    || { tail -n 20 "$out/build.log" >&2; die "the image build through compose failed ($out/build.log)"; }
log "image rrmpc:latest built through compose from $BASE_IMAGE in $(step_time "$t"): $(docker image inspect -f '{{.Size}}' rrmpc:latest | awk '{printf "%.0f MB", $1/1e6}')"

demo() {  # demo PART PROJECT FILE... : compose-demo.sh into $out/PART
    local part="$1" project="$2"; shift 2
    projects+=("$project")
    COMPOSE_PROJECT_NAME="$project" OUT="${out#runs/}/$part" docker/compose-demo.sh "$@" >"$out/$part.log" 2>&1
}

# --- 3: the AUV demo -------------------------------------------------------------
if [[ " $parts " == *" auv "* ]]; then
    t=$(date +%s)
    if demo auv "$prefix-auv" docker-compose.yml; then
        log "auv: auv-long-dos/proposed over 4 containers, outsider refused, trajectory identical to the host's, in $(step_time "$t") ($(grep -o 'orchestrator exit code .*' "$out/auv.log" | head -1))"
    else
        tail -n 15 "$out/auv.log" >&2; fail "auv demo ($out/auv.log)"
    fi
fi

# --- 4: the fleet demo, one container per role seen from the host ------------------
if [[ " $parts " == *" fleet "* ]]; then
    t=$(date +%s)
    project="$prefix-fleet"
    projects+=("$project")   # demo runs in the background: its own += stays in its subshell
    want="$(compose "$project" docker-compose.fleet.yml -- config --services | sort | tr '\n' ' ')"
    demo fleet "$project" docker-compose.fleet.yml &
    demo_pid=$!
    seen= ids=
    while kill -0 "$demo_pid" 2>/dev/null; do
        running="$(compose "$project" docker-compose.fleet.yml -- ps --services --filter status=running 2>/dev/null | sort | tr '\n' ' ')"
        if [[ "$running" == "$want" ]]; then
            seen="$running"
            ids="$(docker ps --no-trunc --filter "label=com.docker.compose.project=$project" \
                   --format '{{.Label "com.docker.compose.service"}} {{.ID}}')"
            break
        fi
        sleep 1
    done
    demo_rc=0; wait "$demo_pid" || demo_rc=$?
    if (( demo_rc != 0 )); then
        tail -n 15 "$out/fleet.log" >&2; fail "fleet demo ($out/fleet.log)"
    elif [[ -z "$seen" ]]; then
        fail "fleet: compose ps never showed every service running at once (want: $want)"
    elif ! .venv/bin/python - "$out/fleet" "$ids" <<'PY'
import json, sys
from pathlib import Path
from rrmpc.orchestrator.generate import compose_service_of
run, ids = Path(sys.argv[1]), dict(line.split() for line in sys.argv[2].splitlines())
manifest, metrics = (json.loads((run / f).read_text()) for f in ("manifest.json", "metrics.json"))
bad = [f"{role}: host {e.get('host')} container {str(e.get('container'))[:12]}"
       for role, e in manifest["roles"].items()
       if e.get("host") != compose_service_of(role) or e.get("container") != ids.get(compose_service_of(role))]
if bad or len(ids) != len(manifest["roles"]) or not metrics["complete"] or metrics["steps"] != manifest["steps"]:
    print(f"[compose-test] fleet manifest/metrics: {'; '.join(bad) or 'roles or steps differ'}", file=sys.stderr)
    sys.exit(1)
print(f"[compose-test] fleet: compose ps showed {len(ids)} containers, one per role; the manifest names each "
      f"role's container and host; metrics complete, {metrics['steps']} steps", file=sys.stderr)
PY
    then
        fail "fleet: the manifest does not match the containers"
    else
        log "fleet: fleet-thesis/proposed over $(wc -w <<<"$want") containers, trajectory identical to the host's, in $(step_time "$t")"
    fi
fi

# --- 5: the fleet across three networks ---------------------------------------------------
if [[ " $parts " == *" mesh "* ]]; then
    t=$(date +%s)
    project="$prefix-mesh"
    projects+=("$project")
    want="$(compose "$project" docker-compose.mesh.yml -- config --services | sort | tr '\n' ' ')"
    # 800 steps: the run must outlast the outsider probes of its three routers (at the same
    # time, each one's control last, which must still hear the run: 400 steps, about 16 s of
    # stepping, once ended before r1's control connected under Compose v1).
    RUN_ARGS="--steps 800" demo mesh "$project" docker-compose.mesh.yml &
    demo_pid=$!
    seen= attached=
    while kill -0 "$demo_pid" 2>/dev/null; do
        running="$(compose "$project" docker-compose.mesh.yml -- ps --services --filter status=running 2>/dev/null | sort | tr '\n' ' ')"
        if [[ "$running" == "$want" ]]; then
            seen="$running"
            # service, container id, and the networks the engine attached it to
            attached="$(docker ps --no-trunc --filter "label=com.docker.compose.project=$project" --format '{{.ID}}' |
                xargs docker inspect -f '{{index .Config.Labels "com.docker.compose.service"}} {{.Id}}{{range $k, $v := .NetworkSettings.Networks}} {{$k}}{{end}}')"
            break
        fi
        sleep 1
    done
    demo_rc=0; wait "$demo_pid" || demo_rc=$?
    if (( demo_rc != 0 )); then
        tail -n 15 "$out/mesh.log" >&2; fail "mesh demo ($out/mesh.log)"
    elif [[ -z "$seen" ]]; then
        fail "mesh: compose ps never showed every service running at once (want: $want)"
    elif ! .venv/bin/python - "$out/mesh" "$project" "$attached" <<'PY'
import json, sys
from pathlib import Path
from rrmpc.orchestrator.generate import compose_service_of
from rrmpc.orchestrator.mesh import plan_mesh
run, project = Path(sys.argv[1]), sys.argv[2]
rows = [line.split() for line in sys.argv[3].splitlines()]
ids = {r[0]: r[1] for r in rows}
nets = {r[0]: sorted(n.removeprefix(f"{project}_") for n in r[2:]) for r in rows}
manifest, metrics = (json.loads((run / f).read_text()) for f in ("manifest.json", "metrics.json"))
mesh = manifest["mesh"]
roles = [r for r in manifest["roles"] if r != "orchestrator"]
plan = plan_mesh(roles, mesh["routers"], mesh["topology"])
bad = [f"{role}: host {e.get('host')} container {str(e.get('container'))[:12]}"
       for role, e in manifest["roles"].items()
       if e.get("host") != compose_service_of(role) or e.get("container") != ids.get(compose_service_of(role))]
bad += [f"{role}: seated on network {mesh['networks'].get(role)}, planned {n}"
        for role, n in plan.networks.items() if mesh["networks"].get(role) != n]
bad += [f"{role}: container on {nets.get(compose_service_of(role))}, not net{n} alone"
        for role, n in plan.networks.items() if nets.get(compose_service_of(role)) != [f"net{n}"]]
bad += [f"router {s}: on {nets.get(s)}" for s, n in (("orchestrator", 0), ("r1", 1), ("r2", 2))
        if nets.get(s) != sorted([f"net{n}", "backbone"])]
if mesh.get("routers_started") != "external" or mesh.get("routers_linked") != ["router/1", "router/2"]:
    bad.append(f"routers: started {mesh.get('routers_started')}, linked {mesh.get('routers_linked')}")
lat = metrics["mesh"].get("latency_ms", {})
if metrics["mesh"].get("routers_recorded") != [0, 1, 2] or not lat.get("hop"):
    bad.append(f"routers recorded {metrics['mesh'].get('routers_recorded')}, hops {sorted(lat.get('hop', {}))}")
if bad or len(ids) != len(manifest["roles"]) + 2 or not metrics["complete"] or metrics["steps"] != manifest["steps"]:
    print(f"[compose-test] mesh manifest/metrics: {'; '.join(bad) or 'containers or steps differ'}", file=sys.stderr)
    sys.exit(1)
per_net = "; ".join(f"net{n}: {', '.join(compose_service_of(r) for r in plan.roles_of(n))}" for n in range(plan.routers))
hops = "; ".join(f"{h} hop(s) p50 {v['p50']:.2f} / p99 {v['p99']:.2f} ms (n {v['n']})" for h, v in lat["hop"].items())
print(f"[compose-test] mesh: {len(ids)} containers ({len(roles)} roles, 3 routers), each role on its own network "
      f"only ({per_net}), as planned; routers 1 and 2 linked to the orchestrator's; metrics complete, "
      f"{metrics['steps']} steps; every router's record in, latency per hop ({lat.get('clock')}): {hops}",
      file=sys.stderr)
PY
    then
        fail "mesh: the manifest or the containers' networks do not match the plan"
    else
        log "mesh: fleet-thesis/proposed across 3 networks over $(wc -w <<<"$want") containers, trajectory identical to the host's, in $(step_time "$t")"
        # The added latency per hop on the realtime clock (lockstep waits for every packet,
        # so its figures include the phases' waiting): 100 steps, not compared with the host.
        t=$(date +%s)
        if OUTSIDER=0 HOST_CHECK=0 RUN_ARGS="--steps 100 --clock realtime" demo mesh-realtime "$project" docker-compose.mesh.yml \
            && hops="$(.venv/bin/python - "$out/mesh-realtime/metrics.json" <<'PY'
import json, sys
m = json.loads(open(sys.argv[1]).read())
lat = m["mesh"].get("latency_ms", {})
if m["mesh"].get("routers_recorded") != [0, 1, 2] or not lat.get("hop") or lat.get("clock") != "realtime":
    sys.exit(1)
print("; ".join(f"{h} hop(s) p50 {v['p50']:.2f} / p99 {v['p99']:.2f} ms (n {v['n']})" for h, v in lat["hop"].items()))
PY
)"; then
            log "mesh: realtime, 100 steps, latency per hop across the containers' routers: $hops, in $(step_time "$t")"
        else
            fail "mesh realtime: no per-hop latency from every router ($out/mesh-realtime.log)"
        fi
    fi
fi

# --- 5b: real-link jamming, the jammer in the controller's network namespace ---------------
if [[ " $parts " == *" jam "* ]]; then
    t=$(date +%s)
    project="$prefix-jam"
    if OUTSIDER=0 HOST_CHECK=0 RUN_ARGS="--steps 110" demo jam "$project" docker-compose.jam.yml; then
        if .venv/bin/python - "$out/jam" <<'PY'
import json, sys
from pathlib import Path
run = Path(sys.argv[1])
metrics, attacks = (json.loads((run / f).read_text()) for f in ("metrics.json", "attacks.json"))
net, rec = metrics.get("network", {}), attacks.get("network", {})
ca = net.get("edges", {}).get("auv/ca", {})
events = rec.get("events", [])
links = rec.get("links", [])
bad = []
if not metrics["complete"]:
    bad.append("run not complete")
if rec.get("jammer") != "external" or len(links) != 1 or (links[0].get("jammer") or {}).get("dev") != "eth0":
    bad.append(f"jammer {rec.get('jammer')}, links {[lk.get('jammer') for lk in links]}")
if not events or not all(e["ok"] for e in events) or [e["event"] for e in events] != ["on", "off"] * (len(events) // 2):
    bad.append(f"changes: {[(e['event'], e['ok']) for e in events]}")
if rec.get("errors"):
    bad.append(f"jammer errors: {rec['errors']}")
if not ca.get("jammed") or ca.get("precision", 0) < 0.95 or ca.get("recall", 0) < 0.95:
    bad.append(f"auv/ca scores {ca}")
if bad:
    print(f"[compose-test] jam: {'; '.join(bad)}", file=sys.stderr)
    sys.exit(1)
print(f"[compose-test] jam: {len(events) // 2} bursts applied by the jammer container on the controller's eth0; "
      f"auv/ca precision {ca['precision']}, recall {ca['recall']} ({ca['intended']} intended, {ca['detected']} "
      f"detected steps; {ca.get('unsent', 0)} the controller sent nothing for); metrics complete, "
      f"{metrics['steps']} steps", file=sys.stderr)
PY
        then
            log "jam: auv-real-link-jam over UDP in 5 containers, the controller's link jammed from its own namespace, in $(step_time "$t")"
        else
            fail "jam: the recording does not show the jam ($out/jam.log)"
        fi
    else
        tail -n 15 "$out/jam.log" >&2; fail "jam demo ($out/jam.log)"
    fi
fi

# --- 6: plain `up`, twice -------------------------------------------------------------
if [[ " $parts " == *" again "* ]]; then
    t=$(date +%s)
    project="$prefix-again"
    projects+=("$project")
    dirs=()
    for n in 1 2; do
        before="$(ls runs/compose 2>/dev/null | sort || true)"  # none yet on a fresh clone
        rc=0
        RUN_ARGS="--steps 20" timeout 600 "${compose_cmd[@]}" --project-directory "$root" -p "$project" \
            -f docker-compose.yml up --exit-code-from orchestrator >"$out/again-$n.log" 2>&1 || rc=$?
        new="$(comm -13 <(echo "$before") <(ls runs/compose 2>/dev/null | sort || true) | head -1)"
        if (( rc != 0 )); then
            tail -n 10 "$out/again-$n.log" >&2; fail "plain up #$n exited with $rc ($out/again-$n.log)"; break
        fi
        if [[ -z "$new" ]] || ! ls "runs/compose/$new"/*.png >/dev/null 2>&1 ||
           ! grep -q '"complete": true' "runs/compose/$new/metrics.json"; then
            fail "plain up #$n: no new complete run directory with figures under runs/compose"; break
        fi
        dirs+=("runs/compose/$new")
    done
    if (( ${#dirs[@]} == 2 )); then
        log "again: two plain 'up --exit-code-from orchestrator' in a row, exit 0 each, new run directories ${dirs[*]}, figures drawn, in $(step_time "$t")"
        # A refused run (a fixed OUT that holds a run): no role may wait for it. Fresh
        # containers, so that a role's state is this up's (created only: never started).
        # A plain up, which waits for every container: with --exit-code-from, compose stops
        # the roles as soon as the orchestrator exits, before they could say why themselves.
        compose "$project" docker-compose.yml -- down --remove-orphans --volumes >/dev/null 2>&1 || true
        t=$(date +%s)
        OUT="${dirs[1]#runs/}" timeout 300 "${compose_cmd[@]}" --project-directory "$root" -p "$project" \
            -f docker-compose.yml up >"$out/again-refused.log" 2>&1 || true
        id="$(compose "$project" docker-compose.yml -- ps -a -q orchestrator 2>/dev/null)"
        rc="$( [[ -n "$id" ]] && docker inspect -f '{{.State.ExitCode}}' "$id" || echo none)"
        started=0 bad=()
        for svc in plant controller attacker; do
            id="$(compose "$project" docker-compose.yml -- ps -a -q "$svc" 2>/dev/null)"
            [[ -n "$id" && "$(docker inspect -f '{{.State.StartedAt}}' "$id")" != 0001-* ]] || continue
            started=$((started + 1))
            [[ "$(docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$id")" == "exited 2" ]] &&
                docker logs "$id" 2>&1 | grep -q 'is not there to join: its orchestrator exited with code 2' || bad+=("$svc")
        done
        if [[ "$rc" != 2 ]] || (( ${#bad[@]} )) || (( $(date +%s) - t > 60 )); then
            fail "refused run: orchestrator exit $rc, roles that did not exit 2 at once: ${bad[*]:-none} ($out/again-refused.log)"
        else
            log "again: a refused run (OUT exists): orchestrator exit 2, $started started role(s) exited 2 at once with one line, in $(step_time "$t")"
        fi
    fi
    compose "$project" docker-compose.yml -- down --remove-orphans --volumes >/dev/null 2>&1 || true
fi

# --- 7: a generated fleet -----------------------------------------------------------
if [[ " $parts " == *" generated "* ]]; then
    t=$(date +%s)
    gen="$out/generated"
    mkdir -p "$gen"
    if .venv/bin/rrmpc generate compose --agents 6 --topology ring --steps 200 --out "$gen/docker-compose.fleet6.yml" >/dev/null \
        && demo generated-run "$prefix-fleet6" "$gen/docker-compose.fleet6.yml"; then
        log "generated: 6 vehicles (rrmpc generate compose), 9 containers, trajectory identical to the host's, in $(step_time "$t")"
    else
        tail -n 15 "$out/generated-run.log" >&2 2>/dev/null || true; fail "generated 6-vehicle fleet ($out/generated-run.log)"
    fi
fi

# --- 8: the router killed mid-run ---------------------------------------------------------
if [[ " $parts " == *" kill "* ]]; then
    t=$(date +%s)
    project="$prefix-kill"
    projects+=("$project")
    kill_out="${out#runs/}/kill"   # OUT of the killed run, under runs/
    run="runs/$kill_out"
    kc() { compose "$project" docker-compose.yml -- "$@"; }
    kill_part() {  # one failure line and return 1 at the first check that fails
        kc down --remove-orphans --volumes >/dev/null 2>&1 || true
        OUT="$kill_out" RUN_ARGS="--steps $KILL_STEPS" kc up --detach >"$out/kill.log" 2>&1 \
            || { tail -n 10 "$out/kill.log" >&2; fail "kill: up --detach failed ($out/kill.log)"; return 1; }
        local orch n=0 deadline=$(( $(date +%s) + 300 )) svc ids=() svcs=()
        orch="$(kc ps -a -q orchestrator)"
        for svc in $(kc config --services); do   # looked up first: each compose call costs ~0.5 s
            [[ "$svc" == orchestrator ]] && continue
            svcs+=("$svc"); ids+=("$(kc ps -a -q "$svc")")
        done
        while (( n < KILL_AFTER )); do
            [[ "$(docker inspect -f '{{.State.Status}}' "$orch")" == running ]] \
                || { fail "kill: the orchestrator stopped before $KILL_AFTER steps ($n recorded)"; return 1; }
            (( $(date +%s) < deadline )) || { fail "kill: no $KILL_AFTER steps in $run/steps.jsonl within 300 s"; return 1; }
            sleep 0.2
            n=$(cat "$run/steps.jsonl" 2>/dev/null | wc -l)
        done
        docker kill "$orch" >/dev/null
        local killed_at
        killed_at=$(date +%s)
        # Every role must exit by itself: no stop, no timeout of ours but this one.
        while (( $(date +%s) - killed_at <= KILL_GRACE )) && [[ -n "$(docker ps -q --filter "label=com.docker.compose.project=$project")" ]]; do
            sleep 0.2
        done
        local running
        running="$(docker ps --filter "label=com.docker.compose.project=$project" --format '{{.Label "com.docker.compose.service"}}' | tr '\n' ' ')"
        docker logs "$orch" >"$out/kill-orchestrator.log" 2>&1 || true
        local bad=() lats=() i lat line status code
        for i in "${!svcs[@]}"; do
            docker logs "${ids[$i]}" >"$out/kill-${svcs[$i]}.log" 2>&1 || true
            read -r status code < <(docker inspect -f '{{.State.Status}} {{.State.ExitCode}}' "${ids[$i]}")
            # Latency from the engine's own clock: the role's exit after the orchestrator's.
            lat="$(awk -v a="$(date -d "$(docker inspect -f '{{.State.FinishedAt}}' "$orch")" +%s.%N)" \
                -v b="$(date -d "$(docker inspect -f '{{.State.FinishedAt}}' "${ids[$i]}")" +%s.%N)" 'BEGIN { printf "%.1f", b - a }')"
            line="$(grep -c "the orchestrator of run compose-.* is gone" "$out/kill-${svcs[$i]}.log" || true)"
            if [[ "$status" != exited || "$code" != 3 || "$line" != 1 ]]; then
                bad+=("${svcs[$i]} ($status, code $code, $line 'is gone' line(s))")
            fi
            lats+=("${svcs[$i]} ${lat} s")
        done
        [[ -z "$running" ]] || { fail "kill: still running $KILL_GRACE s after the orchestrator was killed: $running"; return 1; }
        (( ${#bad[@]} == 0 )) || { fail "kill: roles that did not exit 3 with one 'is gone' line: ${bad[*]} ($out/kill-*.log)"; return 1; }
        local recorded
        recorded=$(wc -l <"$run/steps.jsonl")
        log "kill: orchestrator (the router) killed at step $recorded of $KILL_STEPS; every role exited 3 by itself with one line, after it: ${lats[*]}"
        # The recording: rebuilt on the host, and the host's in-process run over as many steps.
        .venv/bin/rrmpc summarise "$run" >"$out/kill-summarise.log" 2>&1 \
            || { tail -n 5 "$out/kill-summarise.log" >&2; fail "kill: rrmpc summarise $run failed"; return 1; }
        local k
        k="$(.venv/bin/python - "$run/metrics.json" "$recorded" <<'PY'
import json, sys
m, recorded = json.loads(open(sys.argv[1]).read()), int(sys.argv[2])
ok = m["complete"] is False and m.get("summarised") is True and m["steps"] == m["completed_steps"] \
    and abs(m["steps"] - recorded) <= 1
print(m["completed_steps"] if ok else f"bad: complete {m['complete']}, steps {m['steps']}, {recorded} lines")
PY
)"
        [[ "$k" =~ ^[0-9]+$ ]] || { fail "kill: metrics.json of the summarised run: $k"; return 1; }
        local host_out
        host_out="$(mktemp -d)"
        if ! .venv/bin/rrmpc run "$run/scenario.toml" --in-process --no-figures --quiet --steps "$k" \
                --out "$host_out/run" >/dev/null 2>"$out/kill-host.log" ||
           ! .venv/bin/python docker/same_trajectory.py "$run/trajectory.npz" "$host_out/run/trajectory.npz" \
               "[compose-test] kill: the summarised trajectory.npz vs the host's --in-process run over as many steps:"
        then rm -rf "$host_out"; fail "kill: the summarised trajectory is not the host's over $k steps"; return 1; fi
        rm -rf "$host_out"
        log "kill: rrmpc summarise rebuilt $k steps of $KILL_STEPS ($recorded in steps.jsonl), complete: false; identical to the host's $k-step run"
        # Then a plain up of the same project, no cleanup in between: a new run, exit 0.
        local before new rc=0
        before="$(ls runs/compose 2>/dev/null | sort || true)"  # none yet on a fresh clone
        RUN_ARGS="--steps 20" timeout 600 "${compose_cmd[@]}" --project-directory "$root" -p "$project" \
            -f docker-compose.yml up --exit-code-from orchestrator >"$out/kill-again.log" 2>&1 || rc=$?
        new="$(comm -13 <(echo "$before") <(ls runs/compose 2>/dev/null | sort || true) | head -1)"
        (( rc == 0 )) || { tail -n 10 "$out/kill-again.log" >&2; fail "kill: the plain up after the kill exited with $rc ($out/kill-again.log)"; return 1; }
        [[ -n "$new" ]] && grep -q '"complete": true' "runs/compose/$new/metrics.json" \
            || { fail "kill: the plain up after the kill left no new complete run directory under runs/compose"; return 1; }
        log "kill: then a plain 'up --exit-code-from orchestrator' of the same project: exit 0, new run runs/compose/$new"
        kc down --remove-orphans --volumes >/dev/null 2>&1 || true
        [[ -z "$(docker ps -aq --filter "label=com.docker.compose.project=$project")" ]] \
            || { fail "kill: containers of $project left after down"; return 1; }
    }
    KILL_STEPS=400 KILL_AFTER=20 KILL_GRACE=15
    if kill_part; then log "kill: passed in $(step_time "$t")"; fi
    kc down --remove-orphans --volumes >/dev/null 2>&1 || true
fi

# --- 9: cleanup, checked ----------------------------------------------------------------
projects+=("$prefix-build")
cleanup
check_nothing_left
trap - EXIT
total="$(step_time "$t_start")"
if (( ${#failures[@]} )); then
    log "FAILED after $total: ${failures[*]}"
    exit 1
fi
log "ok: every part passed ($parts) in $total; results in $out"
