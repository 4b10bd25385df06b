"""Across networks: the roles behind several Zenoh routers linked to each other only.

* the plan (`rrmpc.orchestrator.mesh.plan_mesh`): who sits on which network, the router links,
  the hops between networks, and one-line refusals;
* the access control every router applies: the routers' faces may route the run's keys, roles
  keep their own rules on their own router and get nothing on another, a router name may not
  be a role; a certificate of another CA is refused by every router;
* end to end: a lockstep fleet-thesis run over a 3-router mesh (full and line, secure; full,
  insecure) is bit-identical to the single-router run; every role's session is linked to its own
  network's router only (the routers' own records of their links, with the certificate CN each
  link authenticated with), and the routers to each other as the plan says;
* a realtime run over the mesh reports the data packets' latencies, and a router that dies ends
  the run in one line with exit code 1;
* routers started elsewhere (``--launch external``, the compose profile): the orchestrator writes
  their configs into the secrets directory and starts none; routers and roles started by hand from
  that directory alone give the same bit-identical run;
* bad ``--mesh*`` input is one line and exit code 2, with no run recorded.

The same run in three Linux network namespaces linked by veth pairs (root) is
``experiments/mesh_netns.sh``, not a test: it changes the machine's network configuration.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import zenoh
from runs import RRMPC, alive, assert_identical, load_npz, open_zenoh, rrmpc, wait_for_steps

from rrmpc.orchestrator.mesh import MAX_ROUTERS, external_endpoints, latency_figures, plan_mesh, router_name
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import Keys
from rrmpc.wire.security import ACL_MESSAGES, access_control, confine_acl, create_run_secrets, role_file_stem

#: Times real-time deadlines, real links or machine-wide state: `make test` runs it by itself.
pytestmark = pytest.mark.alone

FLEET_ROLES = ("plant", "controller/veh/1", "controller/veh/2", "controller/veh/3", "controller/veh/4", "attacker")
STEPS = "30"


# --------------------------------------------------------------------------- the plan
def test_plan_puts_plant_and_attacker_home_and_controllers_round_robin_from_network_1() -> None:
    mesh = plan_mesh(FLEET_ROLES, 3)
    assert mesh.networks == {"plant": 0, "controller/veh/1": 1, "controller/veh/2": 2, "controller/veh/3": 0,
                             "controller/veh/4": 1, "attacker": 0}
    assert mesh.roles_of(0) == ("plant", "controller/veh/3", "attacker")
    assert list(mesh.networks) == list(FLEET_ROLES)  # launch order kept
    assert plan_mesh(FLEET_ROLES, 1).networks == dict.fromkeys(FLEET_ROLES, 0)


def test_full_and_line_links_and_hops() -> None:
    full, line = plan_mesh(FLEET_ROLES, 3, "full"), plan_mesh(FLEET_ROLES, 3, "line")
    assert full.links == ((1, 0), (2, 0), (2, 1))
    assert line.links == ((1, 0), (2, 1))
    assert [full.hops(0, n) for n in range(3)] == [0, 1, 1]
    assert [line.hops(0, n) for n in range(3)] == [0, 1, 2]
    assert line.connects_to(2) == (1,) and full.connects_to(2) == (0, 1) and full.connects_to(0) == ()
    assert [router_name(n) for n in range(3)] == ["orchestrator", "router/1", "router/2"]
    assert full.to_json()["links"] == [[1, 0], [2, 0], [2, 1]]


@pytest.mark.parametrize(("roles", "routers", "topology", "message"), [
    (FLEET_ROLES, 0, "full", "--mesh must be a number of routers from 1 to 8, got 0"),
    (FLEET_ROLES, MAX_ROUTERS + 1, "full", "from 1 to 8, got 9"),
    (FLEET_ROLES, True, "full", "got True"),
    (FLEET_ROLES, 3, "ring", "--mesh-topology must be one of full, line, got 'ring'"),
    (("plant", "controller/auv", "attacker"), 3, "full", "--mesh 3 leaves a network without a role"),
    (FLEET_ROLES, 6, "line", "the scenario has 4 controller(s) for networks 1..5 (at most --mesh 5)"),
])
def test_plan_refuses_in_one_line(roles: tuple[str, ...], routers: int, topology: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")) as e:
        plan_mesh(roles, routers, topology)
    assert "\n" not in str(e.value)


def test_routers_started_elsewhere_are_reached_by_name_and_listen_on_every_address() -> None:
    mesh = plan_mesh(FLEET_ROLES, 3, hosts=["orchestrator", "r1", "r2:7450"], external=True)
    assert mesh.networks == plan_mesh(FLEET_ROLES, 3).networks  # the same seats as a local mesh
    dial, bind = external_endpoints(mesh, "tcp/0.0.0.0:7447")
    assert dial == ["tcp/orchestrator:7447", "tcp/r1:7447", "tcp/r2:7450"]
    assert bind == ["tcp/0.0.0.0:7447", "tcp/0.0.0.0:7447", "tcp/0.0.0.0:7450"]
    dial, bind = external_endpoints(plan_mesh(FLEET_ROLES, 2, hosts=["10.1.0.2", "10.1.0.3"], external=True), None)
    assert dial == ["tcp/10.1.0.2:7447", "tcp/10.1.0.3:7447"] and bind[0] == "tcp/0.0.0.0:7447"
    with pytest.raises(ConfigError, match="network 0 is the embedded router, listening on port 7447"):
        external_endpoints(plan_mesh(FLEET_ROLES, 2, hosts=["o:7000", "r1"], external=True), "tcp/0.0.0.0:7447")
    with pytest.raises(ConfigError, match="names a router twice"):
        external_endpoints(plan_mesh(FLEET_ROLES, 2, hosts=["o", "o:7447"], external=True), None)


@pytest.mark.parametrize(("hosts", "netns", "message"), [
    ((), (), "--mesh with --launch external needs --mesh-hosts H0,H1,.."),
    (("o", "r1"), (), "--mesh-hosts names 2 router(s) for 3 routers"),
    (("o", "r_1", "r2"), (), "not a host name or address with an optional :PORT: 'r_1'"),
    (("o", "r1:0", "r2"), (), "port out of range in 'r1:0'"),
    (("o", "r1", "r1"), (), "--mesh-hosts names a router twice"),
    (("o", "r1", "r2"), ("a", "b"), "--mesh-netns starts the routers and roles here"),
])
def test_bad_plan_of_routers_started_elsewhere_is_one_line(hosts: tuple[str, ...], netns: tuple[str, ...],
                                                          message: str) -> None:
    with pytest.raises(ConfigError) as e:
        plan_mesh(FLEET_ROLES, 3, hosts=hosts, netns=netns, external=True)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_latency_figures_group_by_hops_and_by_path() -> None:
    """A packet tx'd on network 2 of a line, forwarded to a receiver on network 1."""
    mesh = plan_mesh(("plant", "controller/veh/1", "controller/veh/2", "attacker"), 3, "line")
    p = "rrmpc/r"
    tx, rx = f"{p}/data/tx/veh/2->1", f"{p}/data/rx/veh/2->1"
    taps = {2: [(tx, "d", 10.000), (rx, "d", 10.0105)],
            1: [(tx, "d", 10.001), (rx, "d", 10.0103)],
            0: [(tx, "d", 10.003), (rx, "d", 10.010)]}
    got = latency_figures(mesh, taps, p, {"veh/2->1": "controller/veh/2"}, {"veh/2->1": ("controller/veh/1",)})
    assert got["packets"] == 2
    assert got["hop"]["1"]["n"] == 2 and got["hop"]["2"]["n"] == 2  # tx: 2->1, 2->0; rx: 0->1, 0->2
    assert got["hop"]["2"]["max"] == pytest.approx(3.0)
    assert set(got["pair"]) == {"2->1", "2->0", "0->1", "0->2"}
    assert got["pair"]["2->0"]["p50"] == pytest.approx(3.0) and got["pair"]["0->1"]["p50"] == pytest.approx(0.3)
    assert list(got["path"]) == ["3"]  # 2 -> 0 (two links) -> 1 (one link)
    assert got["path"]["3"]["p50"] == pytest.approx(10.3)


# --------------------------------------------------------------------------- access control
def test_every_router_may_route_the_run_and_roles_keep_their_rules() -> None:
    keys = Keys("r")
    roles = ["plant", "controller/auv", "attacker"]
    senders = {"auv/sc": "plant", "auv/ca": "controller/auv"}
    receivers = {"auv/sc": ("controller/auv",), "auv/ca": ("plant",)}
    single = access_control(keys, roles, senders, receivers)
    mesh = access_control(keys, roles, senders, receivers, routers=["router/1", "router/2"])
    extra = [s for s in mesh["subjects"] if s not in single["subjects"]]
    assert extra == [{"id": "routers", "cert_common_names": ["orchestrator", "router/1", "router/2"]}]
    (rule,) = [r for r in mesh["rules"] if r not in single["rules"]]
    assert rule["key_exprs"] == [keys.all] and set(rule["messages"]) == set(ACL_MESSAGES)
    assert rule["flows"] == ["ingress", "egress"]
    assert [p for p in mesh["policies"] if p not in single["policies"]] == [
        {"id": "policy:routers", "rules": ["routers:route"], "subjects": ["routers"]}]
    with pytest.raises(ConfigError, match="router name 'plant' is also a role"):
        access_control(keys, roles, senders, receivers, routers=["plant"])


def test_each_router_grants_only_the_roles_behind_it() -> None:
    keys = Keys("r")
    roles = ["plant", "controller/auv", "attacker"]
    senders = {"auv/sc": "plant", "auv/ca": "controller/auv"}
    receivers = {"auv/sc": ("controller/auv",), "auv/ca": ("plant",)}
    acl = access_control(keys, roles, senders, receivers, routers=["router/1"])
    assert confine_acl(acl, roles) == acl  # one router: the run's ACL as it was
    one = confine_acl(acl, ["controller/auv"])
    assert [p["id"] for p in one["policies"]] == ["policy:controller/auv", "policy:orchestrator", "policy:routers"]
    assert {s["id"] for s in one["subjects"]} == {"role:controller/auv", "role:orchestrator", "routers"}
    assert all(r["id"].split(":")[0] in ("controller/auv", "orchestrator", "routers") for r in one["rules"])
    assert one["default_permission"] == "deny"


# --------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def single_router(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("single") / "run"
    res = rrmpc("run", "fleet-thesis", "--steps", STEPS, "--out", str(out), "--no-figures", "--quiet")
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.process
@pytest.mark.parametrize("flags", [("--mesh", "3"), ("--mesh", "3", "--mesh-topology", "line"),
                                   ("--mesh", "3", "--insecure"),
                                   ("--mesh", "3", "--mesh-hosts", "127.0.0.1,127.0.0.2,127.0.0.3")],
                         ids=["full", "line", "full-insecure", "full-own-addresses"])
def test_lockstep_over_the_mesh_is_bit_identical_and_each_role_uses_its_own_router(
        single_router: Path, tmp_path: Path, flags: tuple[str, ...]) -> None:
    out = tmp_path / "mesh"
    res = rrmpc("run", "fleet-thesis", "--steps", STEPS, "--out", str(out), "--no-figures", "--quiet", *flags)
    assert res.returncode == 0, res.stderr
    assert_identical(load_npz(single_router / "trajectory.npz"), load_npz(out / "trajectory.npz"))

    manifest = json.loads((out / "manifest.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    mesh = metrics["mesh"]
    topology = "line" if "line" in flags else "full"
    plan = plan_mesh(FLEET_ROLES, 3, topology)
    assert mesh["networks"] == manifest["mesh"]["networks"] == plan.networks
    assert mesh["links"] == [list(link) for link in plan.links]
    assert len(set(manifest["mesh"]["endpoints"])) == 3
    if "--mesh-hosts" in flags:
        assert [ep.split("/")[1].rsplit(":", 1)[0] for ep in manifest["mesh"]["endpoints"]] == [
            "127.0.0.1", "127.0.0.2", "127.0.0.3"]
        assert [link["src"].split("/")[1].rsplit(":", 1)[0] for link in mesh["sessions"]["2"]["links"]
                if link["mode"] == "client"] == ["127.0.0.3"]  # veh 2 reached its router on network 2's address
    secure = "--insecure" not in flags
    assert all(ep.startswith("tls/" if secure else "tcp/") for ep in manifest["mesh"]["endpoints"])
    assert mesh["routers_recorded"] == [0, 1, 2]
    sessions = mesh["sessions"]
    router_zid = {int(n): s["zid"] for n, s in sessions.items()}
    assert router_zid[0] == manifest["roles"]["orchestrator"]["zid"]
    for role in FLEET_ROLES:
        zid = manifest["roles"][role]["zid"]
        behind = [int(n) for n, s in sessions.items() for link in s["links"] if link["zid"] == zid]
        assert behind == [plan.networks[role]], f"{role} linked to routers {behind}"
        (link,) = [x for x in sessions[str(behind[0])]["links"] if x["zid"] == zid]
        assert link["mode"] == "client"
        if secure:
            assert link["cn"] == role  # authenticated with its own certificate
    for n, s in sessions.items():
        routers = {int(m) for m, z in router_zid.items() if any(x["zid"] == z for x in s["links"])}
        expected = {b if a == int(n) else a for a, b in plan.links if int(n) in (a, b)}
        assert routers == expected, f"router {n} linked to routers {routers}"
        if secure:
            assert {x["cn"] for x in s["links"] if x["mode"] == "router"} == {router_name(m) for m in expected}
    # Every data packet went to every router's tap; the latencies are reported, never asserted.
    assert mesh["latency_ms"]["packets"] > 0 and "1" in mesh["latency_ms"]["hop"]
    assert ("2" in mesh["latency_ms"]["hop"]) == (topology == "line")


@pytest.mark.process
def test_realtime_over_the_mesh_reports_latency_and_a_dead_router_ends_the_run(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    proc = subprocess.Popen([*RRMPC, "run", "fleet-thesis", "--steps", "40", "--clock", "realtime", "--out",
                             str(out), "--no-figures", "--quiet", "--mesh", "3"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        wait_for_steps(out, 5, proc)
        pid = json.loads((out / "manifest.json").read_text())["mesh"]["router_pids"]["router/1"]
        os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("rrmpc: error: run failed: ")
    assert "router router/1" in last or "left the run" in last, last
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False
    assert metrics["mesh"]["latency_ms"]["clock"] == "realtime"
    assert metrics["mesh"]["latency_ms"]["packets"] > 0


@pytest.mark.process
def test_a_router_admits_only_the_run_and_grants_only_the_roles_behind_it(tmp_path: Path) -> None:
    """Genuine certificates of the run, on their own router and on another network's; a foreign CA's."""
    out, secrets = tmp_path / "rt", tmp_path / "secrets"
    proc = subprocess.Popen([*RRMPC, "run", "fleet-thesis", "--steps", "40", "--clock", "realtime", "--out", str(out),
                             "--no-figures", "--quiet", "--mesh", "3", "--secrets-dir", str(secrets)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    heard: Counter[str] = Counter()
    sessions: list[zenoh.Session] = []
    refused: dict[str, str] = {}

    def conf(role: str, endpoint: str, directory: Path = secrets) -> dict[str, Any]:
        c = json.loads((directory / f"{role_file_stem(role)}.json5").read_text())
        c["connect"]["endpoints"] = [endpoint]
        return c

    try:
        wait_for_steps(out, 2, proc)
        manifest = json.loads((out / "manifest.json").read_text())
        keys, endpoints = Keys(manifest["run_id"]), manifest["mesh"]["endpoints"]
        ears = {"veh/2 on router 2 (its own)": ("controller/veh/2", 2),
                "veh/1 on router 1 (its own)": ("controller/veh/1", 1),
                "veh/1 on router 2": ("controller/veh/1", 2), "plant on router 2": ("plant", 2),
                "veh/2 on router 0": ("controller/veh/2", 0)}
        for name, (role, n) in ears.items():
            session = open_zenoh(conf(role, endpoints[n]))  # the run's CA: the session opens
            sessions.append(session)
            session.declare_subscriber(keys.clock(), lambda _s, name=name: heard.update([name]))
        create_run_secrets(tmp_path / "foreign", ["plant"], endpoints[2])
        try:
            sessions.append(open_zenoh(conf("plant", endpoints[2], tmp_path / "foreign")))
        except zenoh.ZError as exc:
            refused["foreign CA"] = str(exc)
        time.sleep(2.0)  # about 7 steps of clock ticks
    finally:
        for session in sessions:
            session.close()
        try:
            _, err = proc.communicate(timeout=90)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    assert heard["veh/2 on router 2 (its own)"] > 0 and heard["veh/1 on router 1 (its own)"] > 0
    assert heard["veh/1 on router 2"] == heard["plant on router 2"] == heard["veh/2 on router 0"] == 0, heard
    assert "foreign CA" in refused


def _gone(pids: list[int], timeout_s: float) -> bool:
    """Whether every process of ``pids`` ended within ``timeout_s`` s (a zombie counts as ended)."""
    deadline = time.monotonic() + timeout_s
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return not any(alive(p) for p in pids)


@pytest.mark.process
def test_no_router_outlives_a_sigkilled_orchestrator(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    proc = subprocess.Popen([*RRMPC, "run", "fleet-thesis", "--steps", "40", "--clock", "realtime", "--out",
                             str(out), "--no-figures", "--quiet", "--mesh", "3"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True, stdin=subprocess.DEVNULL)
    try:
        wait_for_steps(out, 3, proc)
        manifest = json.loads((out / "manifest.json").read_text())
        routers = list(manifest["mesh"]["router_pids"].values())
        roles = [e["pid"] for r, e in manifest["roles"].items() if r != "orchestrator"]
        proc.kill()
        proc.wait()
        assert _gone(routers, 5.0), "a router outlived its orchestrator"
        assert _gone(roles, 10.0), "a role outlived its orchestrator"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.process
def test_a_realtime_mesh_run_leaves_no_router_behind(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    res = rrmpc("run", "fleet-thesis", "--steps", "10", "--clock", "realtime", "--out", str(out), "--no-figures",
                "--quiet", "--mesh", "2")
    assert res.returncode == 0, res.stderr
    pids = list(json.loads((out / "manifest.json").read_text())["mesh"]["router_pids"].values())
    assert _gone(pids, 5.0)
    lat = json.loads((out / "metrics.json").read_text())["mesh"]["latency_ms"]
    assert lat["clock"] == "realtime" and set(lat["hop"]) == {"1"}


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("args", "message"), [
    (("--mesh", "0"), "--mesh must be a number of routers from 1 to 8, got 0"),
    (("--mesh", "nine"), "--mesh must be a number of routers, got 'nine'"),
    (("--mesh", "-2"), "--mesh must be a number of routers, got '-2'"),
    (("--mesh", "3", "--mesh-topology", "star"), "--mesh-topology must be one of full, line, got 'star'"),
    (("--mesh-topology", "line"), "--mesh-topology goes with --mesh N"),
    (("--mesh", "3", "--in-process"), "--mesh runs the roles as processes"),
    (("--mesh", "3", "--launch", "external"), "--mesh with --launch external needs --mesh-hosts"),
    (("--mesh", "3", "--launch", "external", "--mesh-hosts", "o,r1,r1"), "--mesh-hosts names a router twice"),
    (("--mesh", "7"), "--mesh 7 leaves a network without a role"),
    (("--mesh-hosts", "127.0.0.1"), "--mesh-hosts goes with --mesh N"),
    (("--mesh", "3", "--mesh-hosts", "127.0.0.1,127.0.0.2"), "--mesh-hosts names 2 address(es) for 3 routers"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,router"), "--mesh-hosts: not an IPv4 address: 'router'"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,127.0.0.1"), "--mesh-hosts names an address twice"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,192.0.2.250"), "--mesh-hosts: cannot listen on 192.0.2.250 here"),
    (("--mesh", "3", "--mesh-netns", "a,b"), "--mesh-netns needs --mesh-hosts"),
    (("--mesh", "3", "--mesh-hosts", "127.0.0.1,127.0.0.2,127.0.0.3", "--mesh-netns", "a"),
     "--mesh-netns names 1 namespace(s) for networks 1..2"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,127.0.0.2", "--mesh-netns", "../x"),
     "--mesh-netns: not a network namespace name"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,127.0.0.2", "--mesh-netns", "rrmpc-test-no-such-ns"),
     "no network namespace rrmpc-test-no-such-ns" if os.geteuid() == 0 else "it needs root"),
    (("--mesh", "2", "--mesh-hosts", "127.0.0.1,127.0.0.2", "--listen", "tcp/127.0.0.1:7999"),
     "--mesh-hosts gives every router its address: not with --listen"),
])
def test_bad_mesh_input_is_one_line_and_exit_2(tmp_path: Path, args: tuple[str, ...], message: str) -> None:
    out = tmp_path / "run"
    res = rrmpc("run", "fleet-thesis", "--steps", "3", "--out", str(out), "--quiet", *args, timeout=60)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("rrmpc: error: "), res.stderr
    assert message in res.stderr
    assert not (out / "metrics.json").exists() and not (out / "manifest.json").exists()


def test_a_mesh_for_a_scenario_with_one_controller_is_refused(tmp_path: Path) -> None:
    res = rrmpc("run", "auv-nominal", "--steps", "3", "--out", str(tmp_path / "run"), "--mesh", "3", timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "--mesh 3 leaves a network without a role: the scenario has 1 controller(s)" in res.stderr


# --------------------------------------------------------------------------- routers started elsewhere
ROUTER = [sys.executable, "-m", "rrmpc.orchestrator.router"]
ROLE = [sys.executable, "-m", "rrmpc.orchestrator.role"]


@pytest.mark.parametrize(("args", "message"), [
    ((), "give --config FILE --run-id RUN --record FILE, or --secrets-dir DIR --network n"),
    (("--secrets-dir", "x"), "--secrets-dir DIR needs --network n (1 or more)"),
    (("--secrets-dir", "x", "--network", "0"), "--secrets-dir DIR needs --network n (1 or more)"),
    (("--secrets-dir", "x", "--network", "1", "--run-id", "r"), "stands for --config and --run-id"),
])
def test_bad_router_command_line_is_one_line_and_exit_2(args: tuple[str, ...], message: str) -> None:
    res = subprocess.run([*ROUTER, *args], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("rrmpc-router: error: ") and message in res.stderr, res.stderr


def test_a_router_waits_for_its_files_then_gives_up_in_one_line(tmp_path: Path) -> None:
    from rrmpc.orchestrator import role, router

    assert (router.RUN_ID_FILE, router.RUN_ENDED_FILE) == (role.RUN_ID_FILE, role.RUN_ENDED_FILE)
    (tmp_path / "run-id").write_text("r\n")
    res = subprocess.run([*ROUTER, "--secrets-dir", str(tmp_path), "--network", "2", "--wait-timeout", "0.3"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr == (f"rrmpc-router: error: --secrets-dir {tmp_path}: no complete router_2.json5 within 0.3 s "
                          "(is the orchestrator of a run with --mesh writing there?)\n"), res.stderr


@pytest.mark.process
def test_routers_and_roles_started_by_hand_from_the_secrets_directory(tmp_path: Path, single_router: Path) -> None:
    """``--launch external --mesh 3``: the orchestrator starts nothing; two routers and six roles started
    from the secrets directory alone (each role given its own network's router) run it bit-identically."""
    from rrmpc.wire.session import free_tcp_endpoint

    out, secrets = tmp_path / "run", tmp_path / "secrets"
    ports = [free_tcp_endpoint().rsplit(":", 1)[1] for _ in range(3)]
    hosts = ",".join(f"127.0.0.1:{p}" for p in ports)
    orch = subprocess.Popen([*RRMPC, "run", "fleet-thesis", "--steps", STEPS, "--launch", "external", "--mesh", "3",
                             "--mesh-hosts", hosts, "--listen", f"tcp/127.0.0.1:{ports[0]}", "--secrets-dir",
                             str(secrets), "--out", str(out), "--no-figures", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    plan = plan_mesh(FLEET_ROLES, 3)
    procs = [subprocess.Popen([*ROUTER, "--secrets-dir", str(secrets), "--network", str(n), "--linger-timeout", "1"],
                              stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True) for n in (1, 2)]
    procs += [subprocess.Popen([*ROLE, "--role", role, "--mode", "client", "--connect",
                                f"tls/127.0.0.1:{ports[plan.networks[role]]}", "--secrets-dir", str(secrets),
                                "--linger-timeout", "1", "--connect-timeout", "120"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
              for role in FLEET_ROLES]
    try:
        _, orch_err = orch.communicate(timeout=300)
        outs = [p.communicate(timeout=60) for p in procs]
    finally:
        for p in (orch, *procs):
            if p.poll() is None:
                p.kill()
    assert orch.returncode == 0, orch_err[-3000:]
    assert all(p.returncode == 0 for p in procs), [o[1][-500:] for o in outs]
    assert all(o[0].startswith("ready ") for o in outs[:2]), "each router said it listens"
    for n in (1, 2):
        assert f"--secrets-dir {secrets} --network {n}" in orch_err, "the orchestrator says how to start it"
        conf = json.loads((secrets / f"router_{n}.json5").read_text())
        assert conf["listen"]["endpoints"] == [f"tls/0.0.0.0:{ports[n]}"]
        assert {r["id"] for r in conf["access_control"]["policies"]} == {
            *(f"policy:{r}" for r in plan.roles_of(n)), "policy:orchestrator", "policy:routers"}
    for role in FLEET_ROLES:  # every role's own config names its own network's router
        conf = json.loads((secrets / f"{role_file_stem(role)}.json5").read_text())
        assert conf["connect"]["endpoints"] == [f"tls/127.0.0.1:{ports[plan.networks[role]]}"], role
    manifest = json.loads((out / "manifest.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    assert manifest["mesh"]["routers_started"] == "external" and manifest["mesh"]["router_pids"] == {}
    assert manifest["mesh"]["routers_linked"] == ["router/1", "router/2"]
    assert manifest["mesh"]["networks"] == plan.networks
    # The routers started by hand handed their records over through the secrets directory
    # before the metrics were written: every hop's latency is counted.
    assert metrics["complete"] is True and metrics["mesh"]["routers_recorded"] == [0, 1, 2]
    assert metrics["mesh"]["latency_ms"]["packets"] > 0 and "1" in metrics["mesh"]["latency_ms"]["hop"]
    assert all((secrets / f"router_{n}.record.json").is_file() for n in (1, 2))
    assert_identical(load_npz(out / "trajectory.npz"), load_npz(single_router / "trajectory.npz"))
