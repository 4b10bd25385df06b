"""The message bus a node talks through: Zenoh between processes, or memory in one process.

A node (plant, controller, attacker proxy, and the orchestrator's conductor) only ever
subscribes handlers to key expressions and publishes bytes on keys. Two buses implement
that, so the very same node objects run distributed or in one process:

* `ZenohBus`: a Zenoh session. Zenoh's callbacks only push samples into a queue; the
  owner's thread calls `ZenohBus.dispatch`, which runs one handler at a time, so a node's
  behaviour never depends on Zenoh's thread scheduling. Every publisher is declared with
  an explicit quality of service (`QosPolicy`, `run_qos`): the clock first, data dropped
  rather than blocked on a congested link in the realtime clock, nothing ever lost in
  lockstep.
* `MemoryBus`: an in-memory FIFO. `MemoryBus.drain` delivers every queued message, in
  publication order, to every matching subscription, in subscription order, until the
  queue is empty. Key expressions match with Zenoh's own rules (`zenoh.KeyExpr`).

Payloads are bytes on both buses: every message goes through the same codec either way.
"""

from __future__ import annotations

import queue
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import zenoh

from rrmpc.wire.errors import ConfigError, ZenohConfigError
from rrmpc.wire.keys import Keys
from rrmpc.wire.session import open_session

#: A subscription's handler: ``handler(key, payload)``.
Handler = Callable[[str, bytes], None]


class Bus(Protocol):
    """What a node needs from its transport."""

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        """Call ``handler(key, payload)`` for every message published on a key matching ``key_expr``."""

    def publish(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key``."""


@dataclass(frozen=True)
class Qos:
    """The quality of service one Zenoh publisher is declared with.

    Attributes
    ----------
    congestion_control : zenoh.CongestionControl
        ``BLOCK``: a full transmission queue makes ``put`` wait (nothing lost);
        ``DROP``: the message is dropped instead (a congested link loses, never blocks).
    priority : zenoh.Priority
        The transmission lane (``REAL_TIME`` goes first).
    express : bool
        Send at once instead of waiting to batch it with the next messages.
    reliability : zenoh.Reliability
        ``RELIABLE``: the message may ride a reliable link (TCP, TLS) and is never dropped
        on the way; ``BEST_EFFORT``: it may take a best-effort link (UDP) too, where a lost
        datagram is a lost message.
    """

    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool
    reliability: zenoh.Reliability = field(default_factory=lambda: zenoh.Reliability.RELIABLE)


#: Nothing lost, default lane, batched: the control plane, and every key in lockstep.
RELIABLE = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, express=False)


@dataclass(frozen=True)
class QosPolicy:
    """Which `Qos` each key's publisher gets: the first rule that matches the key, else ``default``.

    Attributes
    ----------
    exact : dict of str to Qos
        Keys with a QoS of their own (e.g. the clock).
    prefixes : tuple of (str, Qos)
        Key prefixes (e.g. every data key), tried in order after ``exact``.
    default : Qos
        Every other key.
    """

    exact: dict[str, Qos] = field(default_factory=dict)
    prefixes: tuple[tuple[str, Qos], ...] = ()
    default: Qos = RELIABLE

    def for_key(self, key: str) -> Qos:
        """The QoS a publisher on ``key`` is declared with.

        Parameters
        ----------
        key : str
            A key expression without wildcards.

        Returns
        -------
        Qos
            The matching rule's QoS.
        """
        if key in self.exact:
            return self.exact[key]
        for prefix, qos in self.prefixes:
            if key.startswith(prefix):
                return qos
        return self.default


def run_qos(keys: Keys, clock: str) -> QosPolicy:
    """The publishers' QoS of a run on ``clock``.

    * The clock (both clocks): ``REAL_TIME`` priority, express, blocking. A tick is tiny
      and must neither wait behind data in a queue nor be lost (a lost tick stalls a step).
    * Data keys (tx and rx of every edge) in ``realtime``: dropped on congestion, on the
      ``DATA_HIGH`` lane (ahead of status reports). A packet that cannot leave now would
      miss its deadline anyway; blocking would hold up the sender's next, fresher packet.
      Not express: Zenoh queues two batches per lane and drops a message that waits 1 ms
      for room, and an express message takes a batch of its own, so a plant publishing a
      measurement per vehicle at once while its transmit thread waits for a CPU would lose
      some; batched, a burst shares one batch (batching only holds a message while the
      link is busy). Best effort: over a UDP link (``udp/`` endpoint) a packet lost on the
      way is lost, as a late one would be useless (over TCP or TLS the link itself is
      reliable, so this changes nothing there). In ``lockstep`` data keys block: the run is a pure function of
      scenario and seed only if no packet is lost except by the attack schedule, and
      every phase waits for each packet's receipt, so a dropped one would stall the
      barrier until its timeout.
    * Everything else (status reports, with the vehicles' dual-mode flags): blocking, never
      lost (the control plane is the recording and the detection mechanism).

    Parameters
    ----------
    keys : Keys
        The run's keys.
    clock : {"lockstep", "realtime"}
        The run's clock.

    Returns
    -------
    QosPolicy
        The policy for `ZenohBus`.
    """
    clock_qos = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.REAL_TIME, express=True)
    if clock != "realtime":
        return QosPolicy(exact=dict.fromkeys(keys.clocks(), clock_qos))
    data = Qos(zenoh.CongestionControl.DROP, zenoh.Priority.DATA_HIGH, express=False,
               reliability=zenoh.Reliability.BEST_EFFORT)
    return QosPolicy(exact=dict.fromkeys(keys.clocks(), clock_qos), prefixes=((f"{keys.prefix}/data/", data),))


@dataclass(frozen=True)
class _Inbound:
    handler: Handler
    key: str
    payload: bytes
    at: float  # time.monotonic() when Zenoh handed the sample over


class ZenohBus:
    """A Zenoh session as a `Bus`, with a single-threaded dispatch queue.

    Parameters
    ----------
    config : zenoh.Config
        The session's configuration (mode, endpoints).
    connect_timeout_s : float
        How long to retry opening the session (a client may start before its router).
    qos : QosPolicy or None
        The publishers' quality of service (`run_qos`); None: `RELIABLE` on every key until
        `use_qos` says otherwise (a role learns its run's clock only from the scenario).
    give_up : callable or None
        Asked between two attempts to open the session: a reason (str) ends the retries
        at once with a `ConfigError` of that reason (e.g. the run is known to be over);
        None goes on retrying.
    """

    def __init__(self, config: zenoh.Config, connect_timeout_s: float = 30.0, qos: QosPolicy | None = None,
                 give_up: Callable[[], str | None] | None = None) -> None:
        self.session = _open_with_retry(config, connect_timeout_s, give_up)
        self._inbox: queue.Queue[_Inbound] = queue.Queue()
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self.qos = qos or QosPolicy()
        #: When the message being dispatched arrived (time.monotonic()), for deadline estimates.
        self.received_at = 0.0

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            self._inbox.put(_Inbound(handler, str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

        self._declared.append(self.session.declare_subscriber(key_expr, on_sample))

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            qos = self.qos.for_key(key)
            pub = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=qos.congestion_control, priority=qos.priority, express=qos.express,
                reliability=qos.reliability)
        pub.put(payload)

    def use_qos(self, qos: QosPolicy) -> None:
        """Declare publishers with ``qos`` from now on; those already declared are declared again.

        Parameters
        ----------
        qos : QosPolicy
            The run's policy (`run_qos`).
        """
        self.qos = qos
        old, self._publishers = self._publishers, {}
        for pub in old.values():
            try:
                pub.undeclare()
            except Exception:  # an undeclared publisher of a closing session: nothing to free
                pass

    def pending(self) -> bool:
        """Whether a message waits in the dispatch queue."""
        return not self._inbox.empty()

    def subscribe_liveliness(self, key_expr: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` when a liveliness token matching ``key_expr`` appears or goes."""

        def on_sample(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._inbox.put(_Inbound(lambda key, _p: handler(key, alive), str(sample.key_expr), b"", time.monotonic()))

        self._declared.append(self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True))

    def declare_token(self, key: str) -> None:
        """Declare this session's liveliness token ``key`` (gone when the session closes)."""
        self._declared.append(self.session.liveliness().declare_token(key))

    def serve(self, key: str, reply: bytes) -> None:
        """Answer every query on ``key`` with ``reply``."""

        def on_query(query: zenoh.Query) -> None:
            query.reply(key, reply)

        self._declared.append(self.session.declare_queryable(key, on_query))

    def query(self, key: str, timeout_s: float) -> list[bytes]:
        """The payloads of every reply to one query on ``key``."""
        return [r.ok.payload.to_bytes() for r in self.session.get(key, timeout=timeout_s) if r.ok is not None]

    def zid(self) -> str:
        return str(self.session.zid())

    def dispatch(self, timeout_s: float) -> bool:
        """Run the handler of one inbound message, waiting up to ``timeout_s``; False if none came."""
        try:
            item = self._inbox.get(timeout=timeout_s)
        except queue.Empty:
            return False
        self.received_at = item.at
        item.handler(item.key, item.payload)
        return True

    def close(self) -> None:
        for handle in reversed(self._declared):
            try:
                handle.undeclare()
            except Exception:  # a closing session may refuse; closing it below frees everything
                pass
        self._declared.clear()
        self.session.close()


class MemoryBus:
    """An in-process `Bus`: deterministic FIFO delivery, driven by `drain`."""

    def __init__(self) -> None:
        self._subscriptions: list[tuple[zenoh.KeyExpr, Handler]] = []
        self._matches: dict[str, list[Handler]] = {}
        self._queue: deque[tuple[str, bytes]] = deque()
        #: When the message being delivered was delivered (time.monotonic()), as `ZenohBus.received_at`.
        self.received_at = 0.0

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        self._subscriptions.append((zenoh.KeyExpr(key_expr), handler))
        self._matches.clear()

    def publish(self, key: str, payload: bytes) -> None:
        self._queue.append((key, payload))

    def pending(self) -> bool:
        """Whether a message waits to be delivered."""
        return bool(self._queue)

    def drain(self) -> int:
        """Deliver every queued message (and those published meanwhile); returns how many."""
        delivered = 0
        while self._queue:
            key, payload = self._queue.popleft()
            self.received_at = time.monotonic()
            for handler in self._handlers(key):
                handler(key, payload)
            delivered += 1
        return delivered

    def _handlers(self, key: str) -> list[Handler]:
        handlers = self._matches.get(key)
        if handlers is None:
            ke = zenoh.KeyExpr(key)
            handlers = self._matches[key] = [h for expr, h in self._subscriptions if expr.intersects(ke)]
        return handlers


def _open_with_retry(config: zenoh.Config, timeout_s: float,
                     give_up: Callable[[], str | None] | None = None) -> zenoh.Session:
    """Clients may start before the router listens (compose, manual launch): retry.

    With ``timeout_s <= 0`` (a router opening its own endpoint) there is one attempt, and
    its `ZenohConfigError` says why it failed. ``give_up`` (see `ZenohBus`) may end the
    retries early with a `ConfigError`."""
    if timeout_s <= 0:
        return open_session(config)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(config)
        except Exception as exc:  # zenoh raises ZError with a message; keep it to one line
            reason = give_up() if give_up is not None else None
            if reason is not None:
                raise ConfigError(reason) from None
            if time.monotonic() > deadline:
                raise ZenohConfigError(f"cannot open the Zenoh session: {str(exc).splitlines()[0]}") from None
            time.sleep(0.5)
