"""A role's runtime over a bus, the base of every node, and a role process's entry helpers.

A node (plant, controller, attacker) is a class whose member handlers react to messages;
it talks only through its `RoleRuntime`, which stands on a `rrmpc.wire.bus.Bus`: Zenoh in
a role process (`RoleRuntime.join`: own session and liveliness token, handlers run one at
a time on the main thread), memory in the in-process harness.

Protocol of the control plane (never attacked; DESIGN.md section 2-3):

* the orchestrator serves the resolved scenario on `Keys.scenario()` (a queryable);
* each role declares a liveliness token `Keys.alive(role)` and publishes status messages
  on `Keys.status(role)`: "ready" {pid, zid}, "phase_done" {k, phase, sent{edge: bool}, ...},
  "received" {edge, k}, "decision" {edge, k, forwarded}, "drop" {edge, reason}, "error";
* the orchestrator publishes on `Keys.clock()`: "tick" {k, phase} and "stop" {reason}.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, NoReturn

import zenoh

from rrmpc.wire.bus import Bus, Handler, ZenohBus
from rrmpc.wire.errors import ConfigError, PacketError, Stop
from rrmpc.wire.keys import Keys, validate_role, validate_run_id
from rrmpc.wire.packets import DataPacket, DropCounter, decode_control, encode, encode_control
from rrmpc.wire.session import add_zenoh_args

log = logging.getLogger("rrmpc.role")


class RoleRuntime:
    """One role's view of the bus: its keys, its status channel, its data sends, its drop counter.

    Parameters
    ----------
    role : str
        The role name (``plant``, ``attacker``, ``controller/auv``, ``controller/veh/<i>``, ...).
    run_id : str
        The run every key lives under.
    bus : Bus
        The transport (`ZenohBus` in a role process, `MemoryBus` in the in-process harness).
    zid : str
        The transport's id of this role, reported in its "ready" message.
    """

    def __init__(self, role: str, run_id: str, bus: Bus, zid: str = "memory") -> None:
        self.role = validate_role(role)
        self.keys = Keys(validate_run_id(run_id))
        self.bus = bus
        self.zid = zid
        self.drops = DropCounter(logger=logging.getLogger(f"rrmpc.{role}"))
        self.finished = False  # set by the node on the clock's "stop"
        self._owned: ZenohBus | None = None

    @classmethod
    def join(cls, role: str, run_id: str, config: zenoh.Config, connect_timeout_s: float = 30.0) -> RoleRuntime:
        """A role process's runtime: its own Zenoh session and liveliness token.

        Use it as a context manager (``with RoleRuntime.join(...) as rt:``): leaving the
        block closes the session, which also withdraws the token.

        Parameters
        ----------
        role, run_id : str
            As for the constructor.
        config : zenoh.Config
            The session's configuration.
        connect_timeout_s : float
            How long to retry reaching the router.

        Returns
        -------
        RoleRuntime
            The runtime, owning its `ZenohBus`.
        """
        keys = Keys(validate_run_id(run_id))
        bus = ZenohBus(config, connect_timeout_s)
        try:
            bus.declare_token(keys.alive(validate_role(role)))
            rt = cls(role, run_id, bus, zid=bus.zid())
        except BaseException:
            bus.close()
            raise
        rt._owned = bus
        return rt

    def __enter__(self) -> RoleRuntime:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owned is not None:
            self._owned.close()
            self._owned = None

    def fetch_scenario(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """Ask the orchestrator for the resolved scenario (retried until it answers)."""
        bus = self._zenoh()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for payload in bus.query(self.keys.scenario(), timeout_s=2.0):
                try:
                    kind, body = decode_control(payload, self.keys.run_id)
                except PacketError as exc:
                    raise ConfigError(f"bad scenario reply from the orchestrator: {exc}") from None
                if kind == "scenario":
                    return body
            time.sleep(0.2)
        raise ConfigError(f"no orchestrator answered on {self.keys.scenario()} within {timeout_s:.0f} s")

    def serve(self) -> None:
        """Run the role's handlers until the clock says "stop"."""
        bus = self._zenoh()
        while not self.finished:
            bus.dispatch(0.2)

    def _zenoh(self) -> ZenohBus:
        if not isinstance(self.bus, ZenohBus):
            raise TypeError("only a runtime over Zenoh fetches its scenario or serves a process")
        return self.bus

    def subscribe(self, key: str, handler: Handler) -> None:
        self.bus.subscribe(key, handler)

    def publish(self, key: str, payload: bytes) -> None:
        self.bus.publish(key, payload)

    def send(self, edge: str, k: int, t_gen: float, arrays: dict[str, Any], meta: dict[str, Any] | None = None) -> None:
        """Publish this role's data packet for step k on the edge's tx key (the attacker's side)."""
        packet = DataPacket(run_id=self.keys.run_id, sender=self.role, edge=edge, k=k, t_gen=t_gen,
                            arrays=arrays, meta=meta or {})
        self.publish(self.keys.tx(edge), encode(packet))

    def status(self, kind: str, **body: Any) -> None:
        self.publish(self.keys.status(self.role), encode_control(kind, body, self.keys.run_id))

    def ready(self) -> None:
        """Tell the orchestrator this role is wired and waits for the clock."""
        self.status("ready", pid=os.getpid(), zid=self.zid)

    def control(self, key: str, payload: bytes) -> tuple[str, dict[str, Any]] | None:
        """Decode a control-plane message; a bad one is dropped and counted, never raised.

        The clock's own kinds are checked beyond the envelope: a "tick" needs an int
        ``k >= 0`` and a known ``phase``, a "stop" an optional string ``reason``.
        """
        try:
            kind, body = decode_control(payload, self.keys.run_id)
            _check_clock_body(kind, body)
        except PacketError as exc:
            self.drops.drop(key, exc)
            return None
        return kind, body


class Node:
    """Base of every role's node: listens to the clock, ends on "stop", hands ticks to `on_tick`.

    Parameters
    ----------
    rt : RoleRuntime
        The role's runtime; the node subscribes its handlers there.
    """

    def __init__(self, rt: RoleRuntime) -> None:
        self.rt = rt
        rt.subscribe(rt.keys.clock(), self.on_clock)

    def on_clock(self, key: str, payload: bytes) -> None:
        msg = self.rt.control(key, payload)
        if msg is None:
            return
        kind, body = msg
        if kind == "stop":
            self.rt.finished = True
        elif kind == "tick":
            self.on_tick(int(body["k"]), str(body["phase"]))

    def on_tick(self, k: int, phase: str) -> None:
        """Step k's phase began (lockstep) or its wall-clock instant came (realtime)."""


#: Phases a "tick" may announce: every phase orchestrator.runner drives (AUV: sense, control,
#: actuate; the fleet adds "mode"). A tick naming any other phase is dropped as malformed.
TICK_PHASES = ("sense", "mode", "control", "actuate")


def _check_clock_body(kind: str, body: dict[str, Any]) -> None:
    """Raise ``PacketError`` if a "tick" or "stop" body is malformed (other kinds pass)."""
    if kind == "tick":
        k, phase = body.get("k"), body.get("phase")
        if not isinstance(k, int) or isinstance(k, bool) or k < 0:
            raise PacketError(f"tick with a bad step k {k!r:.40}", "bad_body")
        if phase not in TICK_PHASES:
            raise PacketError(f"tick with an unknown phase {phase!r:.40}", "bad_body")
        if set(body) - {"k", "phase"}:
            raise PacketError(f"tick with unknown fields {sorted(set(body) - {'k', 'phase'})!r:.60}", "bad_body")
    elif kind == "stop":
        if set(body) - {"reason"} or not isinstance(body.get("reason", ""), str):
            raise PacketError("malformed stop message", "bad_body")


def role_arg_parser(prog: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--run-id", required=True, help="run id (the orchestrator prints it)")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_zenoh_args(parser)
    return parser


def run_role(main: Callable[[argparse.Namespace], None], parser: argparse.ArgumentParser) -> NoReturn:
    """Run a role's main with clean signals and one-line errors.

    SIGINT/SIGTERM end the loop (via `Stop`); configuration problems exit 2 with one line;
    anything unexpected exits 1 with one line (the traceback goes to the log at DEBUG).
    """
    args = parser.parse_args()
    logging.basicConfig(level=args.log_level, format=f"%(asctime)s {parser.prog} %(levelname)s %(message)s")

    def on_signal(signum: int, _frame: Any) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        main(args)
    except Stop:
        sys.exit(0)
    except (ConfigError, ValueError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except Exception as exc:  # pragma: no cover - last resort, keep it to one line
        log.debug("unexpected failure", exc_info=True)
        print(f"{parser.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        sys.exit(1)
    sys.exit(0)

