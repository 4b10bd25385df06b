"""The jammer of one role, as a process of its own: ``python -m rrmpc.orchestrator.jammer``.

A run whose roles are started elsewhere (``rrmpc run --launch external``: the compose profile
``docker-compose.jam.yml``, or roles started by hand) cannot build their links, so its
``[[network.jam]]`` schedules are applied by one jammer per jammed role, started in that role's
network namespace (compose: a service with ``network_mode: "service:<role>"`` and the
``NET_ADMIN`` capability; by hand: ``ip netns exec NS``), on the role's interface there (``--dev``,
default ``eth0``): the same ``tc``/``ip`` calls on the same device side as `rrmpc.orchestrator.netjam`
uses in the namespaces it builds (the role's uplink; ``down``: both directions).

    python -m rrmpc.orchestrator.jammer --secrets-dir DIR --role controller/auv [--dev eth0]

Everything goes through the run's secrets directory (the compose volume the orchestrator and
the roles share), in files written whole and renamed into place (JSON lines appended and flushed):

* ``jam-plan.json`` (the orchestrator, before its router listens): the run id and the planned
  links (`rrmpc.orchestrator.netjam.Link.to_json`: role, schedule, intended windows, edges);
* ``jam-<i>.ready`` (this jammer, link i of the plan): its standing qdisc is in place; the
  device, host name and pid. The orchestrator starts the clock only once every jammer is ready;
* ``jam-t0.json`` (the orchestrator, at the first step's tick): the tick in epoch seconds. The
  jammer times its bursts from it with its own monotonic clock, so the jammer must run on the
  orchestrator's machine (one kernel clock: compose on one host, or namespaces);
* ``jam-<i>.events.jsonl`` (this jammer): one line per on/off change, as the in-process jammer
  records it (wall time after tc returned), then ``{"event": "done", ...}`` once the schedule
  has run out. The orchestrator reads it into ``attacks.json``'s ``network`` and scores the
  edges as for a run whose links it built.

The jammer ends every burst still on and removes its qdiscs when the schedule is over, on
SIGTERM/SIGINT and when ``run-ended`` says the run's orchestrator exited. Like a role of a
secrets directory it then stays until ``run-ended`` (at most ``--linger-timeout`` s), so that
``compose up --exit-code-from orchestrator`` gets the orchestrator's own code. Bad input (no plan
for the role, no iproute2, no NET_ADMIN, no such device) exits 2 with one line.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from rrmpc.orchestrator.netjam import Jammer, Link, external_link, run_command, standing_commands
from rrmpc.orchestrator.role import run_ended
from rrmpc.orchestrator.router import read_json, write_whole
from rrmpc.wire.errors import ConfigError, Stop

__all__ = ["PLAN_FILE", "T0_FILE", "ready_file", "events_file", "read_events",
           "plan_link", "check_device", "serve", "main"]

#: The orchestrator's plan of the run's jammed links (secrets directory).
PLAN_FILE = "jam-plan.json"
#: The first step's tick in epoch seconds (secrets directory).
T0_FILE = "jam-t0.json"
#: How often the jammer looks for the first tick (s): a burst starts at most this late.
T0_POLL_S = 0.002
#: How often it looks for the plan and for ``run-ended`` (s).
POLL_S = 0.05


def ready_file(directory: Path, index: int) -> Path:
    """Where link ``index``'s jammer says it is in place.

    Parameters
    ----------
    directory : Path
        The run's secrets directory.
    index : int
        The link's index in the plan.

    Returns
    -------
    Path
        ``jam-<index>.ready`` in ``directory``.
    """
    return directory / f"jam-{index}.ready"


def events_file(directory: Path, index: int) -> Path:
    """Where link ``index``'s jammer writes its changes, then "done".

    Parameters
    ----------
    directory : Path
        The run's secrets directory.
    index : int
        The link's index in the plan.

    Returns
    -------
    Path
        ``jam-<index>.events.jsonl`` in ``directory``.
    """
    return directory / f"jam-{index}.events.jsonl"


def read_events(path: Path) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """A jammer's events file: ``(changes, its "done" record or None)``; a torn last line is skipped.

    Parameters
    ----------
    path : Path
        ``jam-<i>.events.jsonl``.

    Returns
    -------
    tuple
        The on/off changes in order, and the closing record if the jammer wrote it.
    """
    changes: list[dict[str, Any]] = []
    done = None
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return changes, None
    for line in lines:
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if not isinstance(entry, dict):
            continue
        if entry.get("event") == "done":
            done = entry
        elif entry.get("event") in ("on", "off"):
            changes.append(entry)
    return changes, done


def plan_link(plan: Any, role: str, dev: str) -> tuple[int, Link]:
    """Link ``role``'s index in the orchestrator's plan and the link to apply on ``dev``.

    Parameters
    ----------
    plan : object
        The content of ``jam-plan.json``.
    role : str
        The jammed role this jammer sits beside.
    dev : str
        The role's interface here.

    Returns
    -------
    tuple of (int, Link)
        The link's index in the plan, and the link on ``dev``.

    Raises
    ------
    ConfigError
        A malformed plan, or no link of ``role`` in it.
    """
    links = plan.get("links") if isinstance(plan, dict) else None
    if not isinstance(links, list) or not all(isinstance(lk, dict) for lk in links):
        raise ConfigError(f"{PLAN_FILE}: not a plan of jammed links (no list 'links')")
    roles = [str(lk.get("role")) for lk in links]
    if role not in roles:
        raise ConfigError(f"the run's {PLAN_FILE} jams no role {role!r:.60} (jammed: {', '.join(roles) or 'none'})")
    index = roles.index(role)
    try:
        return index, external_link(links[index], dev)
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{PLAN_FILE}: link {index} of {role} is malformed ({type(exc).__name__}: {exc})") from None


def _run_ended(directory: Path, run_id: str) -> bool:
    return run_ended(directory, run_id) is not None


def _await(what: str, get: Callable[[], Any], timeout_s: float, poll_s: float = POLL_S,
           give_up: Callable[[], bool] = lambda: False) -> Any:
    """``get()`` once it is not None (looked at every ``poll_s``); None if ``give_up()``; `ConfigError`
    after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = get()
        if got is not None:
            return got
        if give_up():
            return None
        if time.monotonic() > deadline:
            raise ConfigError(f"no complete {what} within {timeout_s:g} s (is the orchestrator of the run writing it?)")
        time.sleep(poll_s)


def check_device(link: Link) -> None:
    """Check that iproute2 is here and the link's interface exists in this namespace.

    Parameters
    ----------
    link : Link
        The link to jam (its ``ns_if``: the role's interface).

    Raises
    ------
    ConfigError
        One line naming what is missing.
    """
    missing = [t for t in ("ip", "tc") if shutil.which(t) is None]
    if missing:
        raise ConfigError(f"the jammer needs iproute2 (no {' or '.join(missing)} on PATH): use an image that has it "
                          "(the local base rrmpc-base:bookworm does; python:3.11-slim does not)")
    out = subprocess.run(["ip", "link", "show", "dev", link.ns_if], capture_output=True, text=True,
                         stdin=subprocess.DEVNULL)
    if out.returncode != 0:
        raise ConfigError(f"--dev {link.ns_if}: no such interface in this network namespace (ip -o link lists them)")


def _set_up(link: Link) -> None:
    """The standing qdiscs (drop mode); a refusal is the missing capability, said in one line."""
    for cmd in standing_commands(link):
        try:
            run_command(cmd)
        except (OSError, subprocess.SubprocessError) as exc:
            hint = (" (the jammer needs CAP_NET_ADMIN in the role's namespace: compose cap_add NET_ADMIN, or root)"
                    if "not permitted" in str(exc).lower() else "")
            raise ConfigError(f"cannot set up the jam on {link.ns_if}: {exc}{hint}") from None


def _tear_down(link: Link) -> None:
    if standing_commands(link):
        run_command(["tc", "qdisc", "del", "dev", link.ns_if, "root"], check=False)


def serve(directory: Path, role: str, dev: str, wait_timeout_s: float, linger_timeout_s: float,
          log: TextIO = sys.stderr) -> int:
    """Apply ``role``'s schedule of the run in ``directory`` on ``dev`` (module docstring).

    Parameters
    ----------
    directory : Path
        The run's secrets directory.
    role : str
        The jammed role.
    dev : str
        Its interface in this namespace.
    wait_timeout_s : float
        How long to wait for the plan.
    linger_timeout_s : float
        How long to stay after the schedule for ``run-ended``.
    log : text file
        Where the progress lines go.

    Returns
    -------
    int
        0 (the schedule done, or the run ended before its clock started).

    Raises
    ------
    ConfigError
        Bad input: no plan in time, no link of ``role``, no iproute2, no capability, no device.
    """
    plan = _await(PLAN_FILE, lambda: read_json(directory / PLAN_FILE), wait_timeout_s)
    run_id = str(plan.get("run_id", "")) if isinstance(plan, dict) else ""
    index, link = plan_link(plan, role, dev)
    check_device(link)
    _set_up(link)
    events: TextIO | None = None
    jammer: Jammer | None = None
    try:
        write_whole(ready_file(directory, index), {"run_id": run_id, "role": role, "dev": dev, "mode": link.jam.mode,
                                                   "host": socket.gethostname(), "pid": os.getpid()})
        print(f"rrmpc-jammer: {role}: {link.jam.mode} on {dev}, {len(link.windows)} burst(s); waiting for the "
              f"run's first tick", file=log, flush=True)
        t0 = _await(T0_FILE, lambda: read_json(directory / T0_FILE), max(wait_timeout_s, 300.0), T0_POLL_S,
                    lambda: _run_ended(directory, run_id))
        if t0 is None:
            print(f"rrmpc-jammer: {role}: the run ended before its clock started; nothing jammed", file=log)
            return 0
        t0_epoch = float(t0["t0_epoch_s"])
        events = events_file(directory, index).open("w", encoding="utf-8")  # this run's alone

        def record(entry: dict[str, Any]) -> None:
            assert events is not None
            events.write(json.dumps(entry) + "\n")
            events.flush()

        jammer = Jammer([link], time.monotonic() + (t0_epoch - time.time()), t0_epoch, on_change=record)
        jammer.start()
        while not jammer.finished and not _run_ended(directory, run_id):
            time.sleep(POLL_S)
    finally:
        if jammer is not None:
            jammer.halt()
        _tear_down(link)
        if events is not None and jammer is not None:
            events.write(json.dumps({"event": "done", "run_id": run_id, "role": role, "changes": len(jammer.events),
                                     "errors": jammer.errors, "wall_time_s": round(time.time(), 6)}) + "\n")
            events.close()
    ok = sum(e["ok"] for e in jammer.events) if jammer is not None else 0
    print(f"rrmpc-jammer: {role}: schedule done, {ok} change(s) applied, {len(jammer.errors) if jammer else 0} "
          "failed", file=log, flush=True)
    deadline = time.monotonic() + linger_timeout_s
    while not _run_ended(directory, run_id) and time.monotonic() < deadline:
        time.sleep(0.1)
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring).

    Parameters
    ----------
    argv : list of str or None
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when the schedule is done (or the run ended first), 2 with one line on bad input.
    """
    p = argparse.ArgumentParser(prog="rrmpc-jammer", description="Apply a run's [[network.jam]] schedule of one role "
                                "from inside the role's network namespace.")
    p.add_argument("--secrets-dir", type=Path, required=True, help="the run's secrets directory (jam-plan.json)")
    p.add_argument("--role", required=True, help="the jammed role this jammer sits beside")
    p.add_argument("--dev", default="eth0", help="the role's interface in this namespace (default eth0)")
    p.add_argument("--wait-timeout", type=float, default=300.0, metavar="S",
                   help="how long to wait for the run's plan (default 300)")
    p.add_argument("--linger-timeout", type=float, default=120.0, metavar="S",
                   help="how long to stay after the schedule for the run's run-ended (default 120)")
    args = p.parse_args(argv)

    def on_signal(signum: int, _frame: Any) -> None:
        raise Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        return serve(args.secrets_dir, args.role, args.dev, args.wait_timeout, args.linger_timeout)
    except ConfigError as exc:
        print(f"rrmpc-jammer: error: {exc}", file=sys.stderr)
        return 2
    except Stop:
        return 0


if __name__ == "__main__":
    sys.exit(main())
