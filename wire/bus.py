"""The message bus a node talks through: Zenoh between processes, or memory in one process.

A node (plant, controller, attacker proxy, and the orchestrator's conductor) only ever
subscribes handlers to key expressions and publishes bytes on keys. Two buses implement
that, so the very same node objects run distributed or in one process:

* `ZenohBus`: a Zenoh session. Zenoh's callbacks only push samples into a queue; the
  owner's thread calls `ZenohBus.dispatch`, which runs one handler at a time, so a node's
  behaviour never depends on Zenoh's thread scheduling.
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
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

from rrmpc.wire.errors import ZenohConfigError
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
class _Inbound:
    handler: Handler
    key: str
    payload: bytes


class ZenohBus:
    """A Zenoh session as a `Bus`, with a single-threaded dispatch queue.

    Parameters
    ----------
    config : zenoh.Config
        The session's configuration (mode, endpoints).
    connect_timeout_s : float
        How long to retry opening the session (a client may start before its router).
    """

    def __init__(self, config: zenoh.Config, connect_timeout_s: float = 30.0) -> None:
        self.session = _open_with_retry(config, connect_timeout_s)
        self._inbox: queue.Queue[_Inbound] = queue.Queue()
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            self._inbox.put(_Inbound(handler, str(sample.key_expr), sample.payload.to_bytes()))

        self._declared.append(self.session.declare_subscriber(key_expr, on_sample))

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publishers[key] = self.session.declare_publisher(key)
        pub.put(payload)

    def subscribe_liveliness(self, key_expr: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` when a liveliness token matching ``key_expr`` appears or goes."""

        def on_sample(sample: zenoh.Sample) -> None:
            alive = sample.kind == zenoh.SampleKind.PUT
            self._inbox.put(_Inbound(lambda key, _p: handler(key, alive), str(sample.key_expr), b""))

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

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        self._subscriptions.append((zenoh.KeyExpr(key_expr), handler))
        self._matches.clear()

    def publish(self, key: str, payload: bytes) -> None:
        self._queue.append((key, payload))

    def drain(self) -> int:
        """Deliver every queued message (and those published meanwhile); returns how many."""
        delivered = 0
        while self._queue:
            key, payload = self._queue.popleft()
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


def _open_with_retry(config: zenoh.Config, timeout_s: float) -> zenoh.Session:
    """Clients may start before the router listens (compose, manual launch): retry.

    With ``timeout_s <= 0`` (a router opening its own endpoint) there is one attempt, and
    its `ZenohConfigError` says why it failed."""
    if timeout_s <= 0:
        return open_session(config)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(config)
        except Exception as exc:  # zenoh raises ZError with a message; keep it to one line
            if time.monotonic() > deadline:
                raise ZenohConfigError(f"cannot open the Zenoh session: {str(exc).splitlines()[0]}") from None
            time.sleep(0.5)
