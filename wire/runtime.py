"""The thin Zenoh plumbing every role process shares.

A role process (plant, controller, attacker) is a pure core driven by one event loop:
Zenoh callbacks only push raw samples into a queue, and the main thread handles them one
by one, so a role's behaviour never depends on Zenoh's thread scheduling.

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
import queue
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, NoReturn

import zenoh

from rrmpc.wire.keys import Keys, validate_role, validate_run_id
from rrmpc.wire.packets import DataPacket, DropCounter, decode_control, encode, encode_control
from rrmpc.wire.errors import ConfigError, PacketError, Stop
from rrmpc.wire.session import add_zenoh_args, open_session

log = logging.getLogger("rrmpc.role")


@dataclass(frozen=True)
class Inbound:
    """One sample taken off the wire: which subscription, its key, its raw bytes."""

    tag: str
    key: str
    payload: bytes


class RoleRuntime:
    """Session, liveliness token, status publisher and a single-threaded inbox for one role."""

    def __init__(self, role: str, run_id: str, config: zenoh.Config, connect_timeout_s: float = 30.0) -> None:
        self.role = validate_role(role)
        self.keys = Keys(validate_run_id(run_id))
        self.inbox: queue.Queue[Inbound] = queue.Queue()
        self.drops = DropCounter(logger=logging.getLogger(f"rrmpc.{role}"))
        self.stopping = False
        self.session = _open_with_retry(config, connect_timeout_s)
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role))
        self._status = self.session.declare_publisher(self.keys.status(self.role))
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self.subscribe(self.keys.clock(), "clock")

    # -- wiring -----------------------------------------------------------------
    def subscribe(self, key: str, tag: str) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            self.inbox.put(Inbound(tag, str(sample.key_expr), sample.payload.to_bytes()))

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
        pub.put(payload)

    def send(self, edge: str, k: int, t_gen: float, arrays: dict[str, Any], meta: dict[str, Any] | None = None) -> None:
        """Publish this role's data packet for step k on the edge's tx key (the attacker's side)."""
        packet = DataPacket(run_id=self.keys.run_id, sender=self.role, edge=edge, k=k, t_gen=t_gen,
                            arrays=arrays, meta=meta or {})
        self.publish(self.keys.tx(edge), encode(packet))

    def status(self, kind: str, **body: Any) -> None:
        self._status.put(encode_control(kind, body, self.keys.run_id))

    def fetch_scenario(self, timeout_s: float = 30.0) -> dict[str, Any]:
        """Ask the orchestrator for the resolved scenario (retried until it answers)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.stopping:
            for reply in self.session.get(self.keys.scenario(), timeout=2.0):
                if reply.ok is None:
                    continue
                try:
                    kind, body = decode_control(reply.ok.payload.to_bytes(), self.keys.run_id)
                except PacketError as exc:
                    raise ConfigError(f"bad scenario reply from the orchestrator: {exc}") from None
                if kind == "scenario":
                    return body
            time.sleep(0.2)
        raise ConfigError(f"no orchestrator answered on {self.keys.scenario()} within {timeout_s:.0f} s")

    def control(self, item: Inbound) -> tuple[str, dict[str, Any]] | None:
        """Decode a control-plane message; a bad one is dropped and counted, never raised.

        The clock's own kinds are checked beyond the envelope: a "tick" needs an int
        ``k >= 0`` and a known ``phase``, a "stop" an optional string ``reason``.
        """
        try:
            kind, body = decode_control(item.payload, self.keys.run_id)
            _check_clock_body(kind, body)
        except PacketError as exc:
            self.drops.drop(item.key, exc)
            return None
        return kind, body

    def next(self, timeout_s: float = 0.2) -> Inbound | None:
        try:
            return self.inbox.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def close(self) -> None:
        for sub in self._subscribers:
            sub.undeclare()
        self._token.undeclare()
        self.session.close()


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


def _open_with_retry(config: zenoh.Config, timeout_s: float) -> zenoh.Session:
    """Clients may start before the router listens (compose, manual launch): retry."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(config)
        except Exception as exc:  # zenoh raises ZError with a message; keep it to one line
            if time.monotonic() > deadline:
                raise ConfigError(f"cannot open the Zenoh session: {str(exc).splitlines()[0]}") from None
            time.sleep(0.5)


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


def pid() -> int:
    return os.getpid()
