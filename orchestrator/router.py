"""One router of a run across networks: ``python -m rrmpc.orchestrator.router --config FILE --run-id RUN --record FILE``.

Or, started by whoever runs network n of a run whose orchestrator starts no router
(``rrmpc run --launch external --mesh N``, the compose profile ``docker-compose.mesh.yml``):
``python -m rrmpc.orchestrator.router --secrets-dir DIR --network n [--record FILE]``.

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

With ``--secrets-dir DIR --network n`` the router waits (up to ``--wait-timeout`` s) for its
config ``DIR/router_<n>.json5`` and the run id ``DIR/run-id``, both written by the orchestrator
(and ``docker/compose-orchestrator.sh``) before the embedded router listens; it routes until the
orchestrator's liveliness token, once seen, is gone, or ``DIR/run-ended`` names the run (the
run is over either way), or SIGTERM/SIGINT. Like a role of a secrets directory it then stays
until ``DIR/run-ended`` says the orchestrator exited (at most ``--linger-timeout`` s) and one
second more, so that ``compose up --exit-code-from orchestrator`` (which stops every container
once any one exits) gets the orchestrator's own exit code; then exit 0. Its record goes to the
orchestrator through the same directory: once ``DIR/records-wanted`` names the run (the
orchestrator writes it after the last step, before ``metrics.json``), the router writes its tap
record to ``DIR/router_<n>.record.json`` (so it needs the directory writable), and the
orchestrator's ``mesh`` figures count its hops; with ``--record FILE`` it is also written
there on exit.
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
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, Keys
from rrmpc.wire.session import open_session, zenoh_config

__all__ = ["Tap", "RunWatch", "router_file", "record_file", "write_whole", "read_json", "main"]

#: How often the router notes its links (s).
LINK_POLL_S = 0.2

#: Files of a secrets directory the router reads (the same names `rrmpc.orchestrator.role` reads).
RUN_ID_FILE = "run-id"
RUN_ENDED_FILE = "run-ended"
#: Written by the orchestrator once its run is over and before its metrics: ``{"run_id": ...}``;
#: a router of the secrets directory then writes its record beside it (`record_file`).
RECORDS_WANTED_FILE = "records-wanted"


def record_file(secrets_dir: Path, network: int) -> Path:
    """Where network ``network``'s router started elsewhere leaves its record for the orchestrator.

    Parameters
    ----------
    secrets_dir : Path
        The run's secrets directory.
    network : int
        The network's number (1 or more).

    Returns
    -------
    Path
        ``router_<n>.record.json``: the `Tap` record and the run id, written whole.
    """
    return Path(secrets_dir) / f"router_{network}.record.json"


def router_file(secrets_dir: Path, network: int) -> Path:
    """The config file of network ``network``'s router in a run's secrets directory (``router_<n>.json5``).

    Parameters
    ----------
    secrets_dir : Path
        The run's secrets directory.
    network : int
        The network's number (1 or more).

    Returns
    -------
    Path
        The file the orchestrator writes it to.
    """
    return Path(secrets_dir) / f"router_{network}.json5"


def write_whole(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` through a temporary file renamed into place (a reader sees all or nothing).

    Parameters
    ----------
    path : Path
        The file (a secrets directory's: records, plans, markers).
    obj : object
        Anything `json.dumps` takes.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(obj) + "\n")
    os.replace(tmp, path)


def read_json(path: Path) -> Any:
    """The JSON in a file another process writes whole (`write_whole`).

    Parameters
    ----------
    path : Path
        The file.

    Returns
    -------
    object
        Its content; None if it is absent or unreadable (not yet written).
    """
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def _await_files(secrets_dir: Path, network: int, timeout_s: float) -> tuple[Path, str]:
    """The router's config file and the run id, once the orchestrator wrote both (complete JSON)."""
    config, id_file = router_file(secrets_dir, network), Path(secrets_dir) / RUN_ID_FILE
    deadline = time.monotonic() + timeout_s
    while True:
        missing = []
        try:
            json.loads(config.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            missing.append(config.name)
        try:
            run_id = id_file.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError):
            run_id = ""
        if not run_id:
            missing.append(id_file.name)
        if not missing:
            return config, run_id
        if time.monotonic() >= deadline:
            raise ConfigError(f"--secrets-dir {secrets_dir}: no complete {' or '.join(missing)} within "
                              f"{timeout_s:g} s (is the orchestrator of a run with --mesh writing there?)")
        time.sleep(0.1)


class RunWatch:
    """Whether the run a router started elsewhere serves is over.

    Over once the orchestrator's liveliness token, seen once, is gone, or once the secrets
    directory's ``run-ended`` names the run.

    Parameters
    ----------
    session : zenoh.Session
        The router's own session.
    keys : Keys
        The run's keys.
    secrets_dir : Path
        The run's secrets directory.
    """

    def __init__(self, session: zenoh.Session, keys: Keys, secrets_dir: Path) -> None:
        self.keys = keys
        self.marker = Path(secrets_dir) / RUN_ENDED_FILE
        self.seen = False
        self.gone = False
        self._subscriber = session.liveliness().declare_subscriber(keys.alive(ROLE_ORCHESTRATOR), self._on_token,
                                                                   history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.seen = True
        elif self.seen:
            self.gone = True

    def _names_run(self, name: str) -> bool:
        marker = read_json(self.marker.parent / name)
        return isinstance(marker, dict) and marker.get("run_id") == self.keys.run_id

    def ended(self) -> bool:
        """Whether ``run-ended`` names the run (its orchestrator exited)."""
        return self._names_run(RUN_ENDED_FILE)

    def records_wanted(self) -> bool:
        """Whether the orchestrator asks for the routers' records (``records-wanted`` names the run)."""
        return self._names_run(RECORDS_WANTED_FILE)

    def over(self) -> bool:
        """Whether the run is over (the orchestrator gone, or ``run-ended`` names the run)."""
        return self.gone or self.ended()

    def linger(self, timeout_s: float) -> None:
        """Wait until `ended` (at most ``timeout_s`` s), then one second more if it did."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.ended():
                time.sleep(1.0)
                return
            time.sleep(0.1)

    def close(self) -> None:
        """Undeclare the token subscriber."""
        try:
            self._subscriber.undeclare()
        except Exception:  # the session may already be closing; nothing left to free
            pass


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
    p.add_argument("--config", type=Path, help="the router's Zenoh config (json5)")
    p.add_argument("--run-id", help="the run whose data keys the tap notes")
    p.add_argument("--record", type=Path, help="where the record goes on exit (JSON)")
    p.add_argument("--secrets-dir", type=Path,
                   help="instead of --config and --run-id: the run's secrets directory (router_<n>.json5, run-id)")
    p.add_argument("--network", type=int, help="with --secrets-dir: the network whose router this is (1..N-1)")
    p.add_argument("--wait-timeout", type=float, default=300.0, metavar="S",
                   help="with --secrets-dir: how long to wait for the files (default 300)")
    p.add_argument("--linger-timeout", type=float, default=120.0, metavar="S",
                   help="with --secrets-dir: how long to stay after the run for its run-ended (default 120)")
    args = p.parse_args(argv)
    if args.secrets_dir is None:
        given = args.config is not None and args.run_id is not None and args.record is not None
        bad = None if given and args.network is None else ("give --config FILE --run-id RUN --record FILE, "
                                                           "or --secrets-dir DIR --network n")
    elif args.config is not None or args.run_id is not None or args.network is None or args.network < 1:
        bad = "--secrets-dir DIR needs --network n (1 or more) and stands for --config and --run-id"
    else:
        bad = None
    if bad is not None:
        print(f"rrmpc-router: error: {bad}", file=sys.stderr)
        return 2

    def on_signal(signum: int, _frame: Any) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    parent = os.getppid()
    try:
        config, run_id = ((args.config, args.run_id) if args.secrets_dir is None
                          else _await_files(args.secrets_dir, args.network, args.wait_timeout))
        keys = Keys(run_id)
        conf = zenoh_config(mode="router", config_file=config)
        with open_session(conf) as session:
            tap = Tap(session, keys)
            watch = None if args.secrets_dir is None else RunWatch(session, keys, args.secrets_dir)
            try:
                print(f"ready {session.zid()}", flush=True)
                # Started by the orchestrator: until it is gone (reparented); else until the run is over.
                handed = False  # the record handed to the orchestrator (a router of a secrets directory)
                while os.getppid() == parent if watch is None else not watch.over():
                    tap.poll_links()
                    if watch is not None and not handed and watch.records_wanted():
                        write_whole(record_file(args.secrets_dir, args.network), {"run_id": run_id, **tap.record()})
                        handed = True
                    time.sleep(LINK_POLL_S)
                if watch is not None:
                    watch.linger(args.linger_timeout)
            except Stop:
                pass
            finally:
                if watch is not None:
                    watch.close()
                tap.close()
                if args.record is not None:
                    args.record.write_text(json.dumps(tap.record()) + "\n")
    except (ConfigError, ValueError) as exc:
        print(f"rrmpc-router: error: {exc}", file=sys.stderr)
        return 2
    except Stop:
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
