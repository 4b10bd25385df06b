"""One router of a run across networks: ``python -m rrmpc.orchestrator.router --config FILE --run-id RUN --record FILE``.

The orchestrator starts one such process per network beyond its own (`rrmpc.orchestrator.mesh`)
and supervises it like a role process. It opens a Zenoh session in router mode from its config
(written by the orchestrator: its listen endpoint, the routers it connects to, and in a secure run
TLS with its certificate of the run's CA and the same access control as every router of the run),
prints one line ``ready <zid>`` on stdout once it listens, and routes until SIGTERM/SIGINT, or
until the process that started it (the orchestrator) is gone, so that no router outlives its
run (a SIGKILLed orchestrator included; its roles end by themselves when its liveliness
token goes).

While it runs, a `Tap` notes every data packet of the run that passes the router (key, digest,
``time.monotonic()``) and which sessions are linked to it (their zid, Zenoh mode, certificate
CN, and the link's local and remote endpoints); on exit the record goes to ``--record`` as
JSON, read back by the orchestrator for ``metrics.json``
(`rrmpc.orchestrator.mesh.latency_figures`). Bad configuration exits 2 with one line.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from rrmpc.wire.errors import ConfigError, Stop
from rrmpc.wire.keys import Keys
from rrmpc.wire.session import open_session, zenoh_config

__all__ = ["Tap", "main"]

#: How often the router notes its links (s).
LINK_POLL_S = 0.2


class Tap:
    """What one router saw: every data packet of the run passing it, and the sessions linked to it.

    Parameters
    ----------
    session : zenoh.Session
        The router's own session (a local subscriber: the access control filters remote faces only).
    keys : Keys
        The run's keys; the tap subscribes ``rrmpc/<run_id>/data/**``.
    """

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self.session = session
        self.packets: list[tuple[str, str, float]] = []
        self.links: dict[str, dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(f"{keys.prefix}/data/**", self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        t = time.monotonic()
        digest = hashlib.blake2b(sample.payload.to_bytes(), digest_size=8).hexdigest()
        with self._lock:
            self.packets.append((str(sample.key_expr), digest, t))

    def poll_links(self) -> None:
        """Note every session linked to this router now (kept after it goes)."""
        modes = {str(t.zid): str(t.whatami) for t in self.session.info.transports()}
        for link in self.session.info.links():
            zid = str(link.zid)
            self.links.setdefault(zid, {"zid": zid, "mode": modes.get(zid), "cn": link.auth_identifier,
                                        "src": str(link.src), "dst": str(link.dst)})

    def record(self) -> dict[str, Any]:
        """The record: the router's zid, the links it had, the packets it saw."""
        with self._lock:
            packets = list(self.packets)
        return {"zid": str(self.session.zid()), "links": sorted(self.links.values(), key=lambda x: x["zid"]),
                "packets": packets}

    def close(self) -> None:
        """Undeclare the tap's subscriber."""
        try:
            self._subscriber.undeclare()
        except Exception:  # the session may already be closing; nothing left to free
            pass


def main(argv: list[str] | None = None) -> int:
    """Run one router until SIGTERM/SIGINT; write its record.

    Parameters
    ----------
    argv : list of str or None
        The command line (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on a clean stop, 2 on bad configuration (one line on stderr).
    """
    p = argparse.ArgumentParser(prog="rrmpc-router", description="One Zenoh router of a run across networks.")
    p.add_argument("--config", required=True, type=Path, help="the router's Zenoh config (json5)")
    p.add_argument("--run-id", required=True, help="the run whose data keys the tap notes")
    p.add_argument("--record", required=True, type=Path, help="where the record goes on exit (JSON)")
    args = p.parse_args(argv)

    def on_signal(signum: int, _frame: Any) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    parent = os.getppid()
    try:
        keys = Keys(args.run_id)
        conf = zenoh_config(mode="router", config_file=args.config)
        with open_session(conf) as session:
            tap = Tap(session, keys)
            try:
                print(f"ready {session.zid()}", flush=True)
                while os.getppid() == parent:  # reparented: the orchestrator is gone
                    tap.poll_links()
                    time.sleep(LINK_POLL_S)
            except Stop:
                pass
            finally:
                tap.close()
                args.record.write_text(json.dumps(tap.record()) + "\n")
    except (ConfigError, ValueError) as exc:
        print(f"rrmpc-router: error: {exc}", file=sys.stderr)
        return 2
    except Stop:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
