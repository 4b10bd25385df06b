"""The distributed run: launch one OS process per role, route Zenoh, drive the clock, record.

The orchestrator embeds a Zenoh router (no external server); the roles connect to it as
clients. It serves the resolved scenario, watches every role's liveliness token and
process, and drives one of two clocks (DESIGN.md section 3):

lockstep  per step k, three phases, each a barrier:
          sense    -> plant publishes x(k) on auv/sc
          control  -> controller solves and publishes F^a(.|k) on auv/ca
          actuate  -> plant applies F(k) and steps to x(k+1)
          A phase ends when every participant said it is done, every packet it sent has
          the attacker's decision, and every forwarded packet was acknowledged by its
          receiver. So no packet is lost except by the attack schedule, and the run is a
          pure function of scenario and seed. Receivers never learn about the attack: they
          only see that a packet stamped k did not arrive before the next phase (Remark 2).
realtime  ticks at wall-clock times k delta (sense) and (k + deadline_fraction) delta
          (actuate); whatever has not arrived by then is lost, whoever lost it.
"""

from __future__ import annotations

import json
import os
import platform
import queue
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import zenoh

from rrmpc.orchestrator.layout import Layout, layout_for, role_module
from rrmpc.orchestrator.progress import Progress
from rrmpc.orchestrator.recording import EventLog, make_sink
from rrmpc.orchestrator.status import check_status
from rrmpc.scenario import Scenario, attack_plan_from_scenario
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, ROLE_PLANT, Keys
from rrmpc.wire.errors import PacketError, RunError
from rrmpc.wire.packets import decode_control, encode_control
from rrmpc.wire.session import free_tcp_endpoint, open_session, zenoh_config


@dataclass
class StepBook:
    """What the orchestrator has heard about each (role, step, phase) and (channel, step)."""

    layout: Layout
    done: dict[tuple[str, int, str], dict[str, Any]] = field(default_factory=dict)
    decisions: dict[tuple[str, int], bool] = field(default_factory=dict)
    received: set[tuple[str, int, str]] = field(default_factory=set)

    def phase_complete(self, k: int, phase: str, roles: tuple[str, ...]) -> bool:
        """Every role reported the phase done, every packet it sent on an attackable edge has
        the attacker's decision, and every delivered packet was acknowledged by its receivers."""
        for role in roles:
            body = self.done.get((role, k, phase))
            if body is None:
                return False
            for channel, sent in body.get("sent", {}).items():
                if not sent:
                    continue
                if self.layout.attackable(channel):
                    forwarded = self.decisions.get((channel, k))
                    if forwarded is None:
                        return False
                    if not forwarded:
                        continue
                for receiver in self.layout.receivers.get(channel, ()):
                    if (channel, k, receiver) not in self.received:
                        return False
        return True

    def forget(self, k: int) -> None:
        """Drop step k's entries once recorded (keeps the book small on long runs)."""
        for key in [key for key in self.done if key[1] == k]:
            del self.done[key]
        for key in [key for key in self.decisions if key[1] == k]:
            del self.decisions[key]
        self.received = {r for r in self.received if r[1] != k}


class Orchestrator:
    def __init__(
        self,
        scn: Scenario,
        out_dir: Path,
        run_id: str,
        *,
        listen: str | None = None,
        launch: str = "local",
        progress: bool = True,
        phase_timeout_s: float = 120.0,
        label: str | None = None,
    ) -> None:
        self.scn = scn
        self.out = out_dir
        self.keys = Keys(run_id)
        self.endpoint = listen or free_tcp_endpoint()
        self.launch = launch
        self.phase_timeout_s = phase_timeout_s
        self.inbox: queue.Queue[tuple[str, str, bytes, Any]] = queue.Queue()
        self.layout = layout_for(scn.data)
        self.book = StepBook(self.layout)
        self.roles = self.layout.roles
        self.ready: dict[str, dict[str, Any]] = {}
        self.alive: set[str] = set()
        self.children: dict[str, subprocess.Popen[bytes]] = {}
        self.plan = attack_plan_from_scenario(scn.data)
        self.sink = make_sink(scn)
        self.applied: list[dict[str, Any]] = []
        self.drops: list[dict[str, Any]] = []
        self.overruns = 0
        self.progress = Progress(scn.steps, label or f"{scn.name}/{scn.method}", enabled=progress)
        self.events: EventLog | None = None
        self.wall_s = 0.0

    # ------------------------------------------------------------------ public
    def run(self) -> dict[str, Any]:
        """Run to the end; returns the outcome. Raises RunError (recording kept) on failure."""
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "logs").mkdir(exist_ok=True)
        (self.out / "scenario.toml").write_text(self.scn.to_toml())
        self.events = EventLog(self.out / "events.jsonl")
        self.events.write("run_start", run_id=self.keys.run_id, scenario=self.scn.name, method=self.scn.method,
                          clock=self.scn.clock, seed=self.scn.seed, steps=self.scn.steps, endpoint=self.endpoint)
        t_start = time.monotonic()
        session = open_session(zenoh_config(mode="router", listen=[self.endpoint]))
        handles: list[Any] = []
        failure: RunError | None = None
        try:
            handles = self._wire(session)
            self._launch()
            self._await_ready()
            self._write_manifest(session)
            if self.scn.clock == "lockstep":
                self._run_lockstep()
            else:
                self._run_realtime()
        except RunError as exc:
            failure = exc
        except KeyboardInterrupt:
            failure = RunError("interrupted (SIGINT or SIGTERM)")
        except Exception as exc:  # a bug must still end the run cleanly, recording kept
            import traceback

            (self.out / "logs" / "orchestrator.log").write_text(traceback.format_exc())
            failure = RunError(f"internal error {type(exc).__name__}: {exc} (traceback in logs/orchestrator.log)")
        finally:
            self.wall_s = time.monotonic() - t_start
            self.progress.close()
            self._stop_roles(session, failure)
            for h in handles:
                h.undeclare()
            session.close()
            self._finish(failure)
        if failure is not None:
            raise failure
        return {"wall_s": self.wall_s, "steps": self.sink.completed}

    # ------------------------------------------------------------------ wiring
    def _wire(self, session: zenoh.Session) -> list[Any]:
        reply = encode_control("scenario", {"scenario_toml": self.scn.to_toml(), "run_id": self.keys.run_id},
                               self.keys.run_id)

        def on_query(query: zenoh.Query) -> None:
            query.reply(self.keys.scenario(), reply)

        def on_status(sample: zenoh.Sample) -> None:
            self.inbox.put(("status", str(sample.key_expr), sample.payload.to_bytes(), None))

        def on_alive(sample: zenoh.Sample) -> None:
            self.inbox.put(("alive", str(sample.key_expr), b"", sample.kind))

        self.clock = session.declare_publisher(self.keys.clock())
        return [
            session.declare_queryable(self.keys.scenario(), on_query),
            session.declare_subscriber(self.keys.status_all(), on_status),
            session.liveliness().declare_subscriber(self.keys.alive_all(), on_alive, history=True),
            self.clock,
        ]

    def _launch(self) -> None:
        if self.launch != "local":
            print(f"rrmpc: waiting for roles {', '.join(self.roles)} on {self.endpoint} (run id {self.keys.run_id})",
                  file=sys.stderr)
            return
        for role in self.roles:
            module, extra = role_module(role)
            cmd = [sys.executable, "-m", module, "--run-id", self.keys.run_id,
                   "--mode", "client", "--connect", self.endpoint, *extra]
            log = (self.out / "logs" / f"{role.replace('/', '_')}.log").open("wb")
            self.children[role] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                                   stdin=subprocess.DEVNULL, start_new_session=True)
            log.close()

    def _await_ready(self) -> None:
        timeout = self.scn.data["realtime"]["startup_timeout_s"]
        if self.launch != "local":
            timeout = max(timeout, 300.0)
        self._wait(lambda: all(r in self.ready for r in self.roles), "every role to be ready", timeout)
        for role in self.roles:
            self.events.write("role_ready", role=role, **self.ready[role])

    # ------------------------------------------------------------------ clocks
    def _tick(self, k: int, phase: str) -> None:
        self.clock.put(encode_control("tick", {"k": k, "phase": phase}, self.keys.run_id))

    def _run_lockstep(self) -> None:
        for k in range(self.scn.steps):
            for phase, roles in self.layout.phases:
                self._tick(k, phase)
                self._wait(lambda: self.book.phase_complete(k, phase, roles), f"step {k} phase '{phase}'",
                           self.phase_timeout_s)
            self._record_step(k)

    def _run_realtime(self) -> None:
        dt = self.sink.dt
        frac = self.scn.data["realtime"]["deadline_fraction"]
        t0 = time.monotonic() + 0.2
        for k in range(self.scn.steps):
            self._wait_until(t0 + k * dt)
            self._tick(k, "sense")
            self._wait_until(t0 + (k + frac) * dt)
            self._tick(k, "actuate")
            self._wait(lambda: (ROLE_PLANT, k, "actuate") in self.book.done, f"step {k} actuation", 30.0)
            if time.monotonic() > t0 + (k + 1) * dt:
                self.overruns += 1
            self._record_step(k)
        self._wait_until(time.monotonic() + 2 * dt)  # late controller reports

    def _wait_until(self, t: float) -> None:
        while True:
            left = t - time.monotonic()
            if left <= 0:
                return
            self._pump(min(left, 0.05))

    # ------------------------------------------------------------------ inbox
    def _wait(self, done: Callable[[], bool], what: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise RunError(f"timed out after {timeout_s:.0f} s waiting for {what}{self._who_is_missing()}")
            self._pump(0.05)

    def _who_is_missing(self) -> str:
        gone = [r for r in self.roles if r in self.ready and r not in self.alive]
        return f" (roles not alive: {', '.join(gone)})" if gone else ""

    def _pump(self, timeout_s: float) -> None:
        try:
            item = self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            item = None
        if item is not None:
            self._handle(*item)
        self._check_children()

    def _check_children(self) -> None:
        for role, proc in self.children.items():
            code = proc.poll()
            if code is not None:
                log = self.out / "logs" / f"{role.replace('/', '_')}.log"
                raise RunError(f"role {role} (pid {proc.pid}) exited with code {code} at step "
                               f"{self.sink.completed}{_last_line(log)}")

    def _handle(self, tag: str, key: str, payload: bytes, kind: Any) -> None:
        if tag == "alive":
            try:
                role = self.keys.role_from_alive_key(key)
            except ValueError as exc:
                self._drop(key, str(exc))
                return
            if kind == zenoh.SampleKind.PUT:
                self.alive.add(role)
            else:
                self.alive.discard(role)
                if role in self.roles:
                    raise RunError(f"role {role} left the run (liveliness token lost) at step {self.sink.completed}")
            return
        try:
            role = self.keys.role_from_status_key(key)
            if role not in self.roles:
                raise PacketError(f"status from unknown role {role!r}", "unknown_role")
            msg_kind, body = decode_control(payload, self.keys.run_id)
            check_status(msg_kind, body, self.sink.check)
        except (PacketError, ValueError) as exc:
            self._drop(key, exc.reason if isinstance(exc, PacketError) else str(exc))
            return
        if msg_kind == "ready":
            self.ready[role] = {"pid": body["pid"], "zid": body["zid"]}
        elif msg_kind == "phase_done":
            self.book.done[(role, body["k"], body["phase"])] = body
        elif msg_kind == "decision":
            edge, k, fwd = body["edge"], body["k"], body["forwarded"]
            self.book.decisions[(edge, k)] = fwd
            self.applied.append({"edge": edge, "k": k, "forwarded": fwd})
        elif msg_kind == "received":
            self.book.received.add((body["edge"], body["k"], role))
        elif msg_kind == "drop":
            self.drops.append({"role": role, "edge": body["edge"], "reason": body["reason"]})
            self.events.write("drop", role=role, edge=body["edge"], reason=body["reason"])
        elif msg_kind == "error":
            raise RunError(f"role {role} failed: {body['message']}")

    def _drop(self, key: str, reason: str) -> None:
        """A control-plane message the orchestrator itself could not use: count and log it."""
        self.drops.append({"role": ROLE_ORCHESTRATOR, "key": key, "reason": reason})
        if self.events is not None:
            self.events.write("drop", role=ROLE_ORCHESTRATOR, key=key, reason=reason)

    # ------------------------------------------------------------------ recording
    def _record_step(self, k: int) -> None:
        done = {(role, phase): body for (role, kk, phase), body in self.book.done.items() if kk == k}
        dropped = {ch for (ch, kk), fwd in self.book.decisions.items() if kk == k and not fwd}
        summary = self.sink.record(k, done, dropped)
        self.events.write("step", k=k, **summary)
        self.progress.update(k + 1, **self.sink.progress_fields())
        self.book.forget(k)

    def _write_manifest(self, session: zenoh.Session) -> None:
        import casadi

        roles = {}
        for role in self.roles:
            entry = dict(self.ready[role])
            if role in self.children:
                entry["launched_pid"] = self.children[role].pid
            roles[role] = entry
        roles["orchestrator"] = {"pid": os.getpid(), "zid": str(session.zid()), "zenoh_mode": "router"}
        manifest = {
            "run_id": self.keys.run_id,
            "scenario": self.scn.name,
            "system": self.scn.system,
            "method": self.scn.method,
            "seed": self.scn.seed,
            "steps": self.scn.steps,
            "clock": self.scn.clock,
            "endpoint": self.endpoint,
            "launch": self.launch,
            "roles": roles,
            "versions": {
                "rrmpc": _version(),
                "python": platform.python_version(),
                "eclipse-zenoh": _dist_version("eclipse-zenoh"),
                "casadi": casadi.__version__,
                "numpy": np.__version__,
                "msgpack": _dist_version("msgpack"),
            },
            "git_revision": _git_revision(),
            "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": sys.argv,
        }
        (self.out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")

    def _stop_roles(self, session: zenoh.Session, failure: RunError | None) -> None:
        try:
            self.clock.put(encode_control("stop", {"reason": str(failure) if failure else "done"}, self.keys.run_id))
        except Exception:  # the session may already be unusable; the signals below still work
            pass
        deadline = time.monotonic() + 5.0
        for proc in self.children.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGTERM)
        for proc in self.children.values():
            try:
                proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()

    def _finish(self, failure: RunError | None) -> None:
        attacks = {"plan": self.plan.to_json(), "applied": self.applied}
        (self.out / "attacks.json").write_text(json.dumps(attacks, indent=1) + "\n")
        metrics = self.sink.finish(self.out, self.wall_s)
        metrics.update({
            "complete": failure is None and self.sink.completed == self.scn.steps,
            "error": str(failure) if failure else None,
            "clock": self.scn.clock,
            "dropped_invalid_packets": len(self.drops),
            "clock_overruns": self.overruns if self.scn.clock == "realtime" else 0,
        })
        (self.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if self.events is not None:
            self.events.write("run_end", complete=metrics["complete"], error=metrics["error"], wall_s=self.wall_s)
            self.events.close()


def _signal_group(proc: subprocess.Popen[bytes], sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return f": {lines[-1].strip()}" if lines else ""


def _dist_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _version() -> str | None:
    return _dist_version("rrmpc")


def _git_revision() -> str | None:
    """HEAD of the source tree; in a container image (no git) the revision it was built from."""
    here = Path(__file__).resolve().parent.parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        out = None
    if out is not None and out.returncode == 0 and out.stdout.strip():
        return out.stdout.strip()
    return os.environ.get("RRMPC_GIT_REVISION") or None
