"""Real-link jamming as a scenario feature: ``[network]`` and ``[[network.jam]]``.

* the section (pure): one-line refusals naming the key and the fix, the bursts of a schedule
  (`rrmpc.scenario.jam_windows`), the resolved tree's round trip, an absent section staying absent;
* the orchestrator's plan (pure): names and /30 blocks of the links, the edges a link carries, the
  ``ip``/``tc`` argument lists, the jammer's change order, the applied windows, the scores;
* the cleanup's bookkeeping without root: a dead run's state file naming nothing that exists is
  dropped, a live run's is left alone;
* root (skipped where ``ip netns add`` is not possible): a real realtime AUV run over UDP whose
  controller's uplink (a real veth) drops everything in bursts scores precision and recall >= 0.9
  on ``auv/ca`` in ``metrics.json``, records every on/off change in ``attacks.json`` and leaves no
  namespace, link or state file; after a SIGKILL of the orchestrator ``rrmpc cleanup-network``
  removes what the run left.
"""

from __future__ import annotations

import ipaddress
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from runs import RRMPC, alive, rrmpc, wait_for_steps

from rrmpc.orchestrator import netjam
from rrmpc.orchestrator.jam_scores import clock_origin, edge_scores, match_with_tolerance
from rrmpc.orchestrator.netjam import (
    Link,
    applied_windows,
    cleanup_network,
    jam_commands,
    jam_events,
    link_edges,
    plan_links,
    run_tag,
    setup_commands,
    unjam_commands,
)
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.orchestrator.system import system_of
from rrmpc.scenario import JamConfig, NetworkConfig, jam_windows, scenario_from_text
from rrmpc.wire.errors import ConfigError

#: Times real-time deadlines, real links or machine-wide state: `make test` runs it by itself.
pytestmark = pytest.mark.alone

BASE = """
[scenario]
system = "auv"
clock = "realtime"
steps = 100
[security]
tls = false
"""

JAM = """
[network]
transport = "udp"
[[network.jam]]
role = "controller/auv"
"""


def scenario(extra: str, base: str = BASE):
    return scenario_from_text(base + extra, "test")


# ----------------------------------------------------------------------------- the section
BAD = [
    ("lockstep", BASE.replace("realtime", "lockstep"), "[network]\n", ("[network]", "clock = \"realtime\"")),
    ("udp-tls", BASE.replace("tls = false", ""), "[network]\ntransport = \"udp\"\n", ("network.transport", "tls = false")),
    ("unknown-role", BASE, "[network]\n[[network.jam]]\nrole = \"controller/x\"\n", ("network.jam[1].role", "controller/x")),
    ("no-role", BASE, "[network]\n[[network.jam]]\nmode = \"drop\"\n", ("network.jam[1].role", "required")),
    ("bad-mode", BASE, JAM + "mode = \"jam\"\n", ("network.jam[1].mode", "drop, tbf, down")),
    ("zero-on", BASE, JAM + "on_s = 0\n", ("network.jam[1].on_s",)),
    ("negative-start", BASE, JAM + "start_s = -1\n", ("network.jam[1].start_s",)),
    ("overlap", BASE, JAM + "windows = [[1.0, 2.0], [1.5, 3.0]]\n", ("network.jam[1].windows[2]", "overlaps")),
    ("empty-window", BASE, JAM + "windows = [[2.0, 2.0]]\n", ("network.jam[1].windows[1]", "after")),
    ("windows-and-periodic", BASE, JAM + "windows = [[1.0, 2.0]]\non_s = 1.0\n", ("network.jam[1].windows", "on_s")),
    ("tbf-key-on-drop", BASE, JAM + "rate = \"1mbit\"\n", ("network.jam[1].rate", "tbf")),
    ("bad-rate", BASE, JAM + "mode = \"tbf\"\nrate = \"fast\"\n", ("network.jam[1].rate",)),
    ("twice", BASE, JAM + "[[network.jam]]\nrole = \"controller/auv\"\n", ("network.jam[2].role", "already jammed")),
    ("bad-transport", BASE, "[network]\ntransport = \"sctp\"\n", ("network.transport", "tcp, udp")),
    ("unknown-key", BASE, "[network]\nlatency = 3\n", ("network", "unknown key 'latency'")),
]


@pytest.mark.parametrize("base,extra,needles", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_section_is_one_line_naming_the_key(base: str, extra: str, needles: tuple[str, ...]) -> None:
    with pytest.raises(ConfigError) as info:
        scenario(extra, base)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def test_absent_section_stays_absent() -> None:
    scn = scenario("")
    assert scn.network is None and "network" not in scn.data
    assert "[network]" not in scn.to_toml()


@pytest.mark.parametrize("extra", [JAM, JAM + "count = 3\n", JAM + "windows = [[1.0, 2.0], [3.0, 4.5]]\n",
                                   JAM + "mode = \"tbf\"\n", JAM.replace("controller/auv", "plant") + "mode = \"down\"\n",
                                   "[network]\ntransport = \"udp\"\n"])
def test_resolved_tree_round_trips(extra: str) -> None:
    scn = scenario(extra)
    again = scenario_from_text(scn.to_toml(), "dumped")
    assert again.data == scn.data and again.network == scn.network
    assert scn.with_overrides(seed=4).network == scn.network


def test_tbf_defaults_and_typed_view() -> None:
    net = scenario(JAM + "mode = \"tbf\"\nrate = \"1mbit\"\n").network
    assert isinstance(net, NetworkConfig) and net.transport == "udp" and net.roles == ("controller/auv",)
    jam = net.jam[0]
    assert (jam.mode, jam.rate, jam.burst, jam.latency) == ("tbf", "1mbit", 1600, "20ms")


def test_windows_of_a_schedule() -> None:
    periodic = JamConfig("controller/auv", start_s=2.0, on_s=0.5, off_s=1.5, count=0)
    assert jam_windows(periodic, 9.0) == [(2.0, 2.5), (4.0, 4.5), (6.0, 6.5), (8.0, 8.5)]
    assert jam_windows(periodic, 8.2) == [(2.0, 2.5), (4.0, 4.5), (6.0, 6.5), (8.0, 8.2)]  # ends with the run
    counted = JamConfig("controller/auv", start_s=1.0, on_s=1.0, off_s=1.0, count=2)
    assert jam_windows(counted, 100.0) == [(1.0, 2.0), (3.0, 4.0)]
    explicit = JamConfig("controller/auv", windows=((0.5, 1.0), (3.0, 9.0), (20.0, 21.0)))
    assert jam_windows(explicit, 10.0) == [(0.5, 1.0), (3.0, 9.0)]
    assert jam_windows(periodic, 1.0) == []


@pytest.mark.parametrize("name", ["auv-nominal", "fleet-thesis"])
def test_schema_roles_are_the_layouts(name: str) -> None:
    scn = load_scenario(name)
    assert scn.schema.roles is not None
    assert tuple(scn.schema.roles(scn.config)) == system_of(scn).layout(scn).roles


def test_builtin_example_is_a_short_udp_drop_jam() -> None:
    scn = load_scenario("auv-real-link-jam")
    assert scn.clock == "realtime" and scn.network is not None and scn.network.transport == "udp"
    assert [(j.role, j.mode) for j in scn.network.jam] == [("controller/auv", "drop")]
    assert scn.steps <= 300 and not scn.attack_rules


CLI_BAD = [
    ("lockstep-file", ["run", "{lockstep}"], "clock = \"realtime\""),
    ("clock-override", ["run", "auv-real-link-jam", "--clock", "lockstep"], "[network]"),
    ("listen", ["run", "auv-real-link-jam", "--listen", "udp/127.0.0.1:7447"], "--listen"),
]


@pytest.mark.parametrize("argv,needle", [c[1:] for c in CLI_BAD], ids=[c[0] for c in CLI_BAD])
def test_cli_refuses_in_one_line(tmp_path: Path, argv: list[str], needle: str) -> None:
    (tmp_path / "lockstep.toml").write_text(BASE.replace("realtime", "lockstep") + JAM)
    out = tmp_path / "out"
    states = set(netjam.STATE_DIR.glob("*.json"))
    res = rrmpc(*[a.format(lockstep=tmp_path / "lockstep.toml") for a in argv], "--out", str(out), "--quiet",
                "--no-figures", timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rrmpc: error: ") and needle in lines[0], res.stderr
    assert not (out / "metrics.json").exists() and set(netjam.STATE_DIR.glob("*.json")) <= states


# ----------------------------------------------------------------------------- the plan
SENDERS = {"auv/sc": "plant", "auv/ca": "controller/auv"}
RECEIVERS = {"auv/sc": ("controller/auv",), "auv/ca": ("plant",)}


def test_plan_links_names_blocks_and_edges() -> None:
    net = NetworkConfig("udp", (JamConfig("controller/auv"), JamConfig("plant", mode="down")))
    taken = [ipaddress.IPv4Network("192.0.2.201/32"), ipaddress.IPv4Network("192.0.2.208/29")]
    links = plan_links(net, "run-1", 10.0, SENDERS, RECEIVERS, taken)
    tag = run_tag("run-1")
    assert len(tag) == 8 and int(tag, 16) >= 0
    assert [lk.netns for lk in links] == [f"rrjam-{tag}-0", f"rrjam-{tag}-1"]
    assert all(len(lk.host_if) <= 15 and len(lk.ns_if) <= 15 for lk in links)  # IFNAMSIZ
    assert [(lk.host_ip, lk.ns_ip) for lk in links] == [("192.0.2.205", "192.0.2.206"), ("192.0.2.217", "192.0.2.218")]
    assert links[0].edges == ("auv/ca",)  # the controller's uplink carries what it sends
    assert links[1].edges == ("auv/sc", "auv/ca")  # a link down: both directions
    assert links[0].windows == ((2.0, 2.5), (4.0, 4.5), (6.0, 6.5), (8.0, 8.5))
    with pytest.raises(ConfigError, match="no burst starts before the run ends"):
        plan_links(NetworkConfig("udp", (JamConfig("plant", start_s=20.0),)), "r", 10.0, SENDERS, RECEIVERS)
    with pytest.raises(ConfigError, match="free /30"):
        plan_links(net, "r", 10.0, SENDERS, RECEIVERS, [ipaddress.IPv4Network("192.0.2.192/26")])
    assert link_edges(JamConfig("attacker"), SENDERS, RECEIVERS) == ()


def _link(mode: str, **kw) -> Link:
    jam = JamConfig("controller/auv", mode=mode, **kw)
    return Link("controller/auv", "rrjam-0123abcd-0", "rrj0123abcdh0", "rrj0123abcdn0", "192.0.2.201", "192.0.2.202",
                jam, ((1.0, 1.5),), ("auv/ca",))


def test_commands_are_argument_lists() -> None:
    drop = _link("drop")
    setup = setup_commands(drop)
    assert setup[0] == ["ip", "netns", "add", "rrjam-0123abcd-0"]
    assert ["tc", "-n", "rrjam-0123abcd-0", "qdisc", "add", "dev", "rrj0123abcdn0", "parent", "1:2", "handle", "20:",
            "pfifo", "limit", "0"] in setup
    assert jam_commands(drop)[0][-2:] == ["classid", "1:2"] and "u32" in jam_commands(drop)[0]
    assert unjam_commands(drop) == [["tc", "-n", "rrjam-0123abcd-0", "filter", "del", "dev", "rrj0123abcdn0", "parent",
                                     "1:", "pref", "1"]]
    tbf = _link("tbf", rate="8kbit", burst=1600, latency="20ms")
    assert not any(c[0] == "tc" for c in setup_commands(tbf))  # no standing qdisc
    assert jam_commands(tbf)[0][-7:] == ["tbf", "rate", "8kbit", "burst", "1600", "latency", "20ms"]
    assert unjam_commands(tbf)[0][-3:] == ["dev", "rrj0123abcdn0", "root"]
    down = _link("down")
    assert jam_commands(down) == [["ip", "-n", "rrjam-0123abcd-0", "link", "set", "rrj0123abcdn0", "down"]]
    assert unjam_commands(down)[0][-1] == "up"
    assert all(isinstance(a, str) for c in setup + jam_commands(tbf) for a in c)


def test_change_order_and_applied_windows() -> None:
    a, b = _link("drop"), _link("drop")
    b = Link(**{**b.__dict__, "netns": "rrjam-0123abcd-1", "windows": ((1.5, 2.0),)})
    events = jam_events([a, b])
    assert [(t, i, e) for t, i, e, _ in events] == [(1.0, 0, "on"), (1.5, 0, "off"), (1.5, 1, "on"), (2.0, 1, "off")]
    rec = [{"role": "controller/auv", "event": "on", "wall_time_s": 10.0, "ok": True},
           {"role": "plant", "event": "on", "wall_time_s": 10.5, "ok": True},
           {"role": "controller/auv", "event": "off", "wall_time_s": 11.0, "ok": True},
           {"role": "controller/auv", "event": "on", "wall_time_s": 12.0, "ok": False},
           {"role": "controller/auv", "event": "on", "wall_time_s": 13.0, "ok": True},
           {"role": "controller/auv", "event": "off", "wall_time_s": 13.5, "ok": True}]
    assert applied_windows(rec, "controller/auv") == [(10.0, 11.0), (13.0, 13.5)]


def test_scores_of_a_recording() -> None:
    import numpy as np

    received = np.ones(40, dtype=bool)
    received[[10, 11, 12, 13, 30]] = False  # a burst, and one miss the windows do not explain
    tr = {"ca_received": received, "ca_jammed": np.zeros(40, dtype=bool)}
    t0 = 1000.0
    sc = edge_scores(tr, ["auv/sc", "auv/ca"], ["auv/ca"], [(t0 + 0.95, t0 + 1.35)], t0, 0.1, 0.9)
    assert list(sc) == ["auv/ca"]  # no receipt array for auv/sc
    ca = sc["auv/ca"]
    assert ca["intended_steps"] == [9, 10, 11, 12]  # deadlines (k + 0.9) 0.1 s inside the window
    assert (ca["matched"], ca["detected"], ca["recall"], ca["precision"]) == (4, 5, 1.0, 0.8)
    assert (ca["recall_strict"], ca["precision_strict"]) == (0.75, 0.6)
    # a step whose sender said it sent nothing (its own overrun) is no loss of the link
    own = edge_scores(tr, ["auv/ca"], ["auv/ca"], [(t0 + 0.95, t0 + 1.35)], t0, 0.1, 0.9, {"auv/ca": [30, 3]})["auv/ca"]
    assert (own["detected"], own["unsent"], own["precision"], own["recall"]) == (4, 1, 1.0, 1.0)
    assert ca["unsent"] == 0
    assert match_with_tolerance([1, 2, 3], [2, 3, 4]) == 3 and match_with_tolerance([1], [3]) == 0
    assert clock_origin([(t0 + 1.0, 2), (t0 + 2.0, 11)], 0.1, 0.9) == pytest.approx(t0 + 0.81)


def test_jammed_deadlines_are_the_jams_not_the_runtimes() -> None:
    from rrmpc.orchestrator.realtime import degraded, without_jammed

    summary = {"deadline_loops": 100, "deadline_misses": 27, "deadline_miss_share": 0.27, "clock_overrun_share": 0.0}
    scores = {"auv/ca": {"jammed": True, "intended": 25, "matched": 25, "detected": 27},
              "auv/sc": {"jammed": False, "intended": 0, "matched": 0}}
    out = without_jammed(summary, scores)
    assert (out["deadline_loops"], out["deadline_misses"]) == (75, 2)
    assert (out["deadline_loops_jammed"], out["deadline_misses_jammed"]) == (25, 25)
    assert out["deadline_miss_share"] == pytest.approx(2 / 75) and summary["deadline_misses"] == 27
    assert degraded(summary, 0.05) and not degraded(out, 0.05)
    assert without_jammed(summary, {})["deadline_misses"] == 27


def test_cleanup_keeps_live_runs_and_drops_dead_records(tmp_path: Path) -> None:
    live = {"tag": "aaaaaaaa", "run_id": "live", "pid": os.getpid(), "pid_start": netjam._proc_start(os.getpid()),
            "netns": ["rrjam-aaaaaaaa-0"], "links": ["rrjaaaaaaaah0"], "blocks": []}
    dead = {**live, "tag": "bbbbbbbb", "run_id": "dead", "pid_start": "0", "netns": ["rrjam-bbbbbbbb-0", "not-ours"],
            "links": ["rrjbbbbbbbbh0"]}
    (tmp_path / "aaaaaaaa.json").write_text(json.dumps(live))
    (tmp_path / "bbbbbbbb.json").write_text(json.dumps(dead))  # same pid, another start time: a reused pid
    assert cleanup_network(tmp_path) == []  # nothing of the dead run exists any more
    assert sorted(p.name for p in tmp_path.iterdir()) == ["aaaaaaaa.json"]


# ----------------------------------------------------------------------------- root: a real veth
def _netns_possible() -> str | None:
    """Why real namespaces cannot be made here (None: they can)."""
    if os.geteuid() != 0:
        return "needs root (ip netns add, veth, tc)"
    probe = f"rrjam-probe-{os.getpid()}"
    try:
        made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"no iproute2 here: {exc}"
    if made.returncode != 0:
        return f"ip netns add is not possible here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=10)
    return None


NO_NETNS = _netns_possible()
root = pytest.mark.skipif(NO_NETNS is not None, reason=str(NO_NETNS))

# The built-in example, shorter, solved by the fast path (the machine may be shared: an
# IPOPT overrun would be a miss the link did not cause), its bursts starting half a step
# after a sense tick (a packet leaves about 10 ms after its tick, far from either window edge).
RUN = """
[scenario]
name = "jam-test"
system = "auv"
steps = 110
clock = "realtime"
[security]
tls = false
[solver]
path = "sqp"
[network]
transport = "udp"
[[network.jam]]
role = "controller/auv"
mode = "drop"
start_s = 2.05
on_s = 0.5
off_s = 1.5
"""


def _leftovers(tag: str) -> list[str]:
    names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
    links = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True).stdout
    out = [n for n in names if n.startswith(f"rrjam-{tag}-")]
    out += [w.rstrip(":").split("@")[0] for w in links.split() if w.startswith(f"rrj{tag}")]
    if (netjam.STATE_DIR / f"{tag}.json").exists():
        out.append(str(netjam.STATE_DIR / f"{tag}.json"))
    return out


@root
@pytest.mark.process
def test_real_jam_scores_and_leaves_nothing(tmp_path: Path) -> None:
    (tmp_path / "jam.toml").write_text(RUN)
    out, run_id = tmp_path / "run", f"jamtest-{os.getpid()}"
    t = time.monotonic()
    res = rrmpc("run", str(tmp_path / "jam.toml"), "--out", str(out), "--run-id", run_id, "--no-figures", "--quiet",
                timeout=120)
    wall = time.monotonic() - t
    assert res.returncode == 0, res.stderr
    assert _leftovers(run_tag(run_id)) == []
    attacks = json.loads((out / "attacks.json").read_text())["network"]
    [link] = attacks["links"]
    assert link["role"] == "controller/auv" and link["edges"] == ["auv/ca"] and link["schedule"]["mode"] == "drop"
    events = attacks["events"]
    assert [e["event"] for e in events] == ["on", "off"] * 5 and all(e["ok"] for e in events)
    for on, off in zip(events[::2], events[1::2]):
        assert on["intended_s"] == off["intended_s"]
        assert on["wall_time_s"] >= attacks["t0_epoch_s"] + on["intended_s"][0]
        # The jammer sleeps to each change's wall time; a loaded machine wakes it late, so the
        # applied window (what the scores use) is at least the intended 0.5 s, less what tc took.
        assert on["intended_s"][1] - on["intended_s"][0] == pytest.approx(0.5)
        assert off["wall_time_s"] - on["wall_time_s"] > 0.45
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] and metrics["network"]["t0_source"] == "orchestrator"
    ca = metrics["network"]["edges"]["auv/ca"]
    assert ca["jammed"] and ca["intended"] >= 20
    assert ca["precision"] >= 0.9 and ca["recall"] >= 0.9, (ca, round(wall, 1))


@root
@pytest.mark.process
def test_sigkill_leftovers_are_removed_by_cleanup_network(tmp_path: Path) -> None:
    (tmp_path / "jam.toml").write_text(RUN.replace("steps = 110", "steps = 600"))
    out, run_id = tmp_path / "run", f"jamkill-{os.getpid()}"
    tag = run_tag(run_id)
    proc = subprocess.Popen([*RRMPC, "run", str(tmp_path / "jam.toml"), "--out", str(out), "--run-id", run_id,
                             "--no-figures", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    pids: list[int] = []
    try:
        wait_for_steps(out, 25, proc, timeout_s=60)  # past the first burst
        pids = [e["pid"] for r, e in json.loads((out / "manifest.json").read_text())["roles"].items()
                if r != "orchestrator"]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert f"rrjam-{tag}-0" in _leftovers(tag)  # a SIGKILL leaves the namespace (no handler ran)
        res = rrmpc("cleanup-network", timeout=60)
        assert res.returncode == 0, res.stderr
        assert f"removed network namespace rrjam-{tag}-0" in res.stdout
        assert all(line.strip() for line in res.stdout.splitlines())
        assert _leftovers(tag) == []
        again = rrmpc("cleanup-network", timeout=60)
        assert again.returncode == 0 and f"rrjam-{tag}" not in again.stdout
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=10)
        for pid in pids:  # the run's roles outside the namespace end once the orchestrator's token is gone
            deadline = time.monotonic() + 15
            while alive(pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        subprocess.run([*RRMPC, "cleanup-network"], capture_output=True, timeout=60)


@root
@pytest.mark.process
def test_run_removes_dead_runs_leftovers_and_nothing_else(tmp_path: Path) -> None:
    """``rrmpc run`` with a [network] jam first removes what a dead run recorded (one line), never a
    namespace of the prefix that no state file names."""
    dead, foreign = f"rrjam-{run_tag(f'dead-{os.getpid()}')}-0", f"rrjam-{run_tag(f'foreign-{os.getpid()}')}-0"
    gone = subprocess.Popen(["true"])
    gone.wait()  # a pid that no longer runs
    state = netjam.STATE_DIR / f"{run_tag(f'dead-{os.getpid()}')}.json"
    (tmp_path / "jam.toml").write_text(RUN.replace("steps = 110", "steps = 30"))
    try:
        for ns in (dead, foreign):
            subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True)
        state.parent.mkdir(parents=True, exist_ok=True)
        state.write_text(json.dumps({"tag": "x", "run_id": "dead", "pid": gone.pid, "pid_start": "1", "netns": [dead],
                                     "links": [], "blocks": []}))
        res = rrmpc("run", str(tmp_path / "jam.toml"), "--out", str(tmp_path / "run"), "--no-figures", "--quiet",
                    timeout=120)
        assert res.returncode == 0, res.stderr
        said = [line for line in res.stderr.splitlines() if "dead runs left" in line]
        assert len(said) == 1 and f"removed network namespace {dead}" in said[0], res.stderr
        names = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split()
        assert dead not in names and foreign in names and not state.exists()
    finally:
        for ns in (dead, foreign):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        state.unlink(missing_ok=True)


def _sh(*cmd: str) -> None:
    subprocess.run(list(cmd), check=True, capture_output=True, text=True, timeout=20)


@root
@pytest.mark.process
def test_external_jammer_beside_a_role_started_elsewhere(tmp_path: Path) -> None:
    """``--launch external``: the orchestrator only plans the jam; the jammed role and its jammer
    (``python -m rrmpc.orchestrator.jammer``) run in a namespace the test builds, as a compose
    container and its ``network_mode: service:`` jammer would. Same ground truth and scores as
    a run whose links the orchestrator built; the jammer leaves no qdisc behind."""
    tag = f"{os.getpid() % 100000}"
    ns, host_if, ns_if = f"rrxt-{tag}", f"rrxh{tag}", f"rrxn{tag}"
    host_ip, ns_ip = "192.0.2.253", "192.0.2.254"
    secrets, out, run_id = tmp_path / "secrets", tmp_path / "run", f"jamext-{tag}"
    (tmp_path / "jam.toml").write_text(RUN.replace("steps = 110", "steps = 90"))
    procs: list[subprocess.Popen[str]] = []
    try:
        _sh("ip", "netns", "add", ns)
        _sh("ip", "link", "add", host_if, "type", "veth", "peer", "name", ns_if)
        _sh("ip", "link", "set", ns_if, "netns", ns)
        _sh("ip", "addr", "add", f"{host_ip}/30", "dev", host_if)
        _sh("ip", "link", "set", host_if, "up")
        _sh("ip", "-n", ns, "link", "set", "lo", "up")
        _sh("ip", "-n", ns, "addr", "add", f"{ns_ip}/30", "dev", ns_if)
        _sh("ip", "-n", ns, "link", "set", ns_if, "up")
        port = netjam.free_port(socket.SOCK_DGRAM)
        endpoint = f"udp/{host_ip}:{port}"
        orch = subprocess.Popen([*RRMPC, "run", str(tmp_path / "jam.toml"), "--launch", "external", "--listen",
                                 endpoint, "--secrets-dir", str(secrets), "--out", str(out), "--run-id", run_id,
                                 "--no-figures", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, stdin=subprocess.DEVNULL)
        procs.append(orch)
        role = [sys.executable, "-m", "rrmpc.orchestrator.role", "--mode", "client", "--connect", endpoint,
                "--secrets-dir", str(secrets), "--linger-timeout", "10"]
        in_ns = ["ip", "netns", "exec", ns]
        for cmd in ([*role, "--role", "plant"], [*role, "--role", "attacker"],
                    [*in_ns, *role, "--role", "controller/auv"],
                    [*in_ns, sys.executable, "-m", "rrmpc.orchestrator.jammer", "--secrets-dir", str(secrets),
                     "--role", "controller/auv", "--dev", ns_if, "--linger-timeout", "10"]):
            procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                          stdin=subprocess.DEVNULL))
        _, err = orch.communicate(timeout=150)
        assert orch.returncode == 0, err
        (secrets / "run-ended").write_text(json.dumps({"run_id": run_id, "code": 0}))  # as compose's entry point
        jammer = procs[-1]
        _, jam_err = jammer.communicate(timeout=30)
        assert jammer.returncode == 0, jam_err
        qdiscs = subprocess.run(["tc", "-n", ns, "qdisc", "show", "dev", ns_if], capture_output=True, text=True)
        assert "htb" not in qdiscs.stdout and "pfifo" not in qdiscs.stdout, qdiscs.stdout
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.communicate(timeout=10)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", host_if], capture_output=True)
    attacks = json.loads((out / "attacks.json").read_text())["network"]
    [link] = attacks["links"]
    assert attacks["jammer"] == "external" and attacks["errors"] == []
    assert link["jammer"]["dev"] == ns_if == link["jammed_dev"] and link["edges"] == ["auv/ca"]
    events = attacks["events"]
    assert [e["event"] for e in events] == ["on", "off"] * 4 and all(e["ok"] for e in events)
    assert all(e["wall_time_s"] >= attacks["t0_epoch_s"] + e["intended_s"][0] for e in events[::2])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"]
    ca = metrics["network"]["edges"]["auv/ca"]
    assert ca["jammed"] and ca["intended"] >= 16
    assert (metrics["deadline_loops_jammed"], metrics["deadline_misses_jammed"]) == (ca["intended"], ca["matched"])
    assert ca["precision"] >= 0.9 and ca["recall"] >= 0.9, ca
