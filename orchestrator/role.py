"""One role process: ``python -m rrmpc.orchestrator.role --role ROLE --run-id RUN [--connect EP]``.

The process joins the run's Zenoh router, asks the orchestrator for the resolved
scenario, builds the node of its role through the system registry (the same node
objects the in-process harness composes on a memory bus), reports ready and serves the
node's handlers until the clock says "stop". Roles: ``plant``, ``attacker``, and the
system's controllers (``controller/auv``, ``controller/veh/<i>``, ...).

A role never outlives nor mistakes its run:

* it needs the orchestrator's liveliness token ``Keys.alive("orchestrator")`` on the
  router (none within ``--orchestrator-timeout`` s: exit 2, one line), and ends by itself
  as soon as that token goes (the orchestrator killed or its router gone): one line
  ("the orchestrator of run RUN is gone ..."), exit 3 (`EXIT_ORCHESTRATOR_GONE`), at once:
  without closing its Zenoh session, whose close would wait 10 s for a router that is gone;
* it joins only the run it was started for: the scenario reply's ``run_id`` and
  ``run_nonce`` must be the ``--run-id`` and ``--run-nonce`` it was given (else exit 2).

SIGINT/SIGTERM end it cleanly; bad configuration exits 2 with one line.
``--keys FILE`` is the role's key ring of the run (written by the orchestrator into the run
directory's ``secrets/``); without it the role's packets are unauthenticated (insecure run).

``--secrets-dir DIR`` (the compose demos: a volume the orchestrator writes with ``rrmpc run
--secrets-dir DIR``) stands for ``--zenoh-config DIR/<role file stem>.json5 --keys
DIR/<role file stem>.keys.json``; the role waits up to ``--connect-timeout`` s for both
files to appear (one line and exit 2 if they do not). If ``DIR/run-nonce`` is there too
(whoever starts the orchestrator with ``$RRMPC_RUN_NONCE`` may write it, as
``docker/compose-orchestrator.sh`` does) it is the run nonce, unless ``--run-nonce`` or
``$RRMPC_RUN_NONCE`` says otherwise. Without ``--run-id`` the run id is ``DIR/run-id``
(written by ``docker/compose-orchestrator.sh``, which draws a fresh one per start), waited
for like the other files; with it, the two must agree.

After the run, a role started with ``--secrets-dir`` stays until ``DIR/run-ended`` says its
orchestrator exited (at most ``--linger-timeout`` s; `linger`), so that ``compose up
--exit-code-from orchestrator`` gets the orchestrator's own exit code.

A role never waits long for a run that is not there: ``DIR/run-ended`` (``{"run_id",
"code"}``, written by ``docker/compose-orchestrator.sh`` when its ``rrmpc run`` exits, e.g.
because it refused the run) ends the wait for the files and for the router at once, with
one line and exit 2.
"""

from __future__ import annotations

import argparse
import hmac
import json
import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from rrmpc.orchestrator.system import registry, system_of
from rrmpc.scenario import Scenario, scenario_from_text
from rrmpc.wire.auth import KeyRing, keyring_filename
from rrmpc.wire.bus import ZenohBus, run_qos
from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import CONTROLLER_PREFIX, ROLE_ORCHESTRATOR, validate_run_id
from rrmpc.wire.packets import warm_up
from rrmpc.wire.runtime import PACKET_REPORT_HOLD_S, RoleRuntime, role_arg_parser, run_role
from rrmpc.wire.session import zenoh_config_from_args

#: Exit code of a role whose orchestrator went away mid-run.
EXIT_ORCHESTRATOR_GONE = 3

#: Environment variable giving the run nonce when ``--run-nonce`` is not on the command line.
RUN_NONCE_ENV = "RRMPC_RUN_NONCE"

#: File of a ``--secrets-dir`` holding the run nonce (optional; see the module docstring).
RUN_NONCE_FILE = "run-nonce"

#: File of a ``--secrets-dir`` holding the run id (optional with ``--run-id``; see the module docstring).
RUN_ID_FILE = "run-id"

#: File of a ``--secrets-dir`` the orchestrator writes once its router listens (its endpoint; a
#: readiness check that needs no connection, e.g. of a compose healthcheck over UDP).
ROUTER_READY_FILE = "router-ready"

#: File of a ``--secrets-dir`` saying the run's orchestrator exited: ``{"run_id": ..., "code": N}``.
RUN_ENDED_FILE = "run-ended"

#: Exit code of ``rrmpc run`` for bad input (a refused run).
_EXIT_REFUSED = 2

#: How often a role polls its ``--secrets-dir`` for its files.
_SECRETS_POLL_S = 0.1

#: How long a role stays after its orchestrator exited (`linger`): the orchestrator's container exits first.
_LINGER_AFTER_S = 1.0

log = logging.getLogger("rrmpc.role")


class OrchestratorWatch:
    """The orchestrator's liveliness token, seen from a role process.

    Parameters
    ----------
    rt : RoleRuntime
        The role's runtime over Zenoh.
    """

    def __init__(self, rt: RoleRuntime) -> None:
        if not isinstance(rt.bus, ZenohBus):
            raise TypeError("only a role process over Zenoh watches its orchestrator")
        self.rt, self.bus = rt, rt.bus
        self.key = rt.keys.alive(ROLE_ORCHESTRATOR)
        self.seen = False
        self.bus.subscribe_liveliness(self.key, self.on_token)

    def on_token(self, key: str, alive: bool) -> None:
        """The token appeared (``alive``) or went: the latter ends this process."""
        if alive:
            self.seen = True
            return
        # The token also goes when a run ends normally, and Zenoh orders the clock's "stop" and
        # the token's loss only per channel: handle what is already queued before concluding.
        deadline = time.monotonic() + 1.0
        while not self.rt.finished and time.monotonic() < deadline:
            self.bus.dispatch(0.05)
        if self.rt.finished:
            return
        print(f"rrmpc.orchestrator.role: {self.rt.role}: the orchestrator of run {self.rt.keys.run_id} is gone "
              f"(its liveliness token went: orchestrator or router dead or unreachable); exiting with code "
              f"{EXIT_ORCHESTRATOR_GONE}", file=sys.stderr, flush=True)
        # At once, without closing the session: the router that would take the goodbye is most
        # likely gone too, and Zenoh's close then waits out its own timeout (10 s) and fails.
        logging.shutdown()
        sys.stdout.flush()
        os._exit(EXIT_ORCHESTRATOR_GONE)

    def await_orchestrator(self, timeout_s: float) -> None:
        """Return once the token is there; `ConfigError` (one line) if it is not within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self.seen:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ConfigError(f"no orchestrator of run {self.rt.keys.run_id} on the router "
                                  f"(no liveliness token {self.key} within {timeout_s:g} s)")
            self.bus.dispatch(min(left, 0.1))


def check_run(info: dict[str, object], run_id: str, run_nonce: str | None) -> None:
    """Raise `ConfigError` unless the scenario reply is of the run this role was started for.

    Parameters
    ----------
    info : dict
        The body of the orchestrator's scenario reply.
    run_id : str
        The role's ``--run-id``.
    run_nonce : str or None
        The role's ``--run-nonce`` (None: not given; the nonce is then not checked).
    """
    if info.get("run_id") != run_id:
        raise ConfigError(f"the orchestrator serves run {str(info.get('run_id'))!r:.60}, not {run_id!r}; not joining")
    if run_nonce is None:
        log.warning("no --run-nonce given: joining run %s without checking it is the run this role was started for",
                    run_id)
        return
    got = info.get("run_nonce")
    if not isinstance(got, str) or not hmac.compare_digest(got.encode(), run_nonce.encode()):
        raise ConfigError(f"the orchestrator of run {run_id} is not the one this role was started for "
                          "(run nonce mismatch: another run with the same id and endpoint); not joining")


class SecretsFiles(NamedTuple):
    """What a role takes from its ``--secrets-dir`` (`await_secrets`)."""

    config: Path  #: ``<stem>.json5``, the Zenoh client configuration
    keys: Path  #: ``<stem>.keys.json``, the key ring
    nonce: str | None  #: the content of ``run-nonce`` (None: absent)
    run_id: str | None  #: the content of ``run-id`` (None: absent and not needed)


def run_ended(directory: Path, run_id: str | None) -> str | None:
    """Why the run is not there to join, if ``directory`` says its orchestrator exited; else None.

    Parameters
    ----------
    directory : Path
        The run's secrets directory.
    run_id : str or None
        The run this role joins, if known: a marker of another run (a stale file) is ignored.

    Returns
    -------
    str or None
        One line naming the run and the orchestrator's exit code, or None.
    """
    try:
        marker = json.loads((directory / RUN_ENDED_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None  # absent (the usual case) or being written: looked at again at the next poll
    if not isinstance(marker, dict):
        return None
    ended, code = marker.get("run_id"), marker.get("code")
    if run_id is not None and ended != run_id:
        return None
    why = "it refused the run: bad input, see its log" if code == _EXIT_REFUSED else "see its log"
    return (f"run {str(ended)[:64]} is not there to join: its orchestrator exited with code {str(code)[:8]} "
            f"({why}); not joining")


def await_secrets(directory: Path, role: str, timeout_s: float, run_id: str | None = None) -> SecretsFiles:
    """The role's Zenoh config and key ring in ``directory``, once both exist (and the run nonce and id).

    Parameters
    ----------
    directory : Path
        The run's secrets directory (``rrmpc run --secrets-dir``), possibly not written yet.
    role : str
        This role.
    timeout_s : float
        How long to wait for the files.
    run_id : str or None
        The role's ``--run-id``; None: the run id is ``run-id`` in ``directory``, waited for too.

    Returns
    -------
    SecretsFiles
        ``<stem>.json5``, ``<stem>.keys.json`` (both there and parsing as JSON, i.e. completely
        written), the content of ``run-nonce`` (None if absent) and the run id (``run_id`` if
        given, else the content of ``run-id``).

    Raises
    ------
    ConfigError
        If the files are not there within ``timeout_s`` (one line naming what is missing), if
        the run's orchestrator has exited already (``run-ended``), or if ``run-id`` names
        another run than ``run_id``.
    """
    from rrmpc.wire.security import role_file_stem  # the certificate stack only where credentials are read

    config = directory / f"{role_file_stem(role)}.json5"
    keys = directory / keyring_filename(role)
    id_file = directory / RUN_ID_FILE
    deadline = time.monotonic() + timeout_s
    while True:
        file_id = _read_optional(directory, RUN_ID_FILE)
        ended = run_ended(directory, run_id or file_id)
        if ended is not None:
            raise ConfigError(ended)
        missing = [p.name for p in (config, keys) if not p.is_file()]
        if run_id is None and file_id is None:
            missing.append(id_file.name)
        if not missing:
            # Written by another process right now? Both are JSON: wait until they parse.
            try:
                for p in (config, keys):
                    json.loads(p.read_text(encoding="utf-8"))
                break
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                missing = [f"complete {p.name} ({type(exc).__name__})"]
        if time.monotonic() >= deadline:
            raise ConfigError(f"--secrets-dir {directory}: no {' or '.join(missing)} within {timeout_s:g} s "
                              "(is the orchestrator writing this run's secrets there?)")
        time.sleep(_SECRETS_POLL_S)
    if run_id is not None and file_id is not None and file_id != run_id:
        raise ConfigError(f"--run-id {run_id}, but --secrets-dir {directory} holds the secrets of run "
                          f"{file_id[:64]}; not joining")
    return SecretsFiles(config, keys, _read_optional(directory, RUN_NONCE_FILE), run_id or file_id)


def _read_optional(directory: Path, name: str) -> str | None:
    """The stripped content of ``directory/name``, None if absent or empty; `ConfigError` if unreadable."""
    try:
        return (directory / name).read_text().strip() or None
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ConfigError(f"--secrets-dir {directory}: cannot read {name}: {exc.strerror or exc}") from None


#: The scenario parsed last in this process, with its text (`parse_scenario`).
_parsed: tuple[str, Scenario] | None = None


def parse_scenario(text: str) -> Scenario:
    """The scenario of ``text`` as the orchestrator served it; parsed once per process.

    A role forked by the run's zygote (`rrmpc.orchestrator.zygote`) finds the text the
    zygote parsed from the orchestrator's reply already parsed; any other text is parsed
    (and validated) here. A scenario is a pure function of its text.

    Parameters
    ----------
    text : str
        The scenario's TOML, as in the orchestrator's scenario reply.

    Returns
    -------
    Scenario
        The validated scenario.
    """
    global _parsed
    if _parsed is None or _parsed[0] != text:
        _parsed = (text, scenario_from_text(text, "scenario from the orchestrator"))
    return _parsed[1]


#: Realtime: how much lower each controller's CPU priority is than the shared roles' when a
#: run has several controllers (``nice`` steps; each is about 1.25x less CPU weight on Linux).
CONTROLLER_NICE = 5


def yield_to_shared_roles(role: str, roles: tuple[str, ...] | list[str]) -> int:
    """Realtime: with several controllers, run each one at a lower CPU priority than the rest.

    Every controller's loop runs through the same plant, attacker proxy and orchestrator
    (clock, router, recording). With m controllers solving at once on a few cores, the
    scheduler's equal shares left each shared role 1/(m + 3) of the CPU: at m = 64 they fell
    behind, their backlog held up every loop, and the control plane's blocking publishers
    then stalled the whole fleet. So, when a run has more than one controller, each runs
    `CONTROLLER_NICE` steps nicer (what any process may do to itself, no privilege needed);
    a run's only controller (the AUV's) is left as it is. Scheduling only: no result of a
    lockstep run depends on it, and lockstep runs never call it.

    Parameters
    ----------
    role : str
        This process's role.
    roles : sequence of str
        Every role of the run.

    Returns
    -------
    int
        The niceness added (0: none).
    """
    controllers = [r for r in roles if r.startswith(CONTROLLER_PREFIX)]
    if role not in controllers or len(controllers) < 2:
        return 0
    try:
        os.nice(CONTROLLER_NICE)
    except OSError:  # a platform without nice(2): the role runs all the same
        return 0
    return CONTROLLER_NICE


def main(args: argparse.Namespace) -> None:
    """Join the run as ``args.role`` and serve until the orchestrator stops the run."""
    file_nonce = None
    give_up: Callable[[], str | None] | None = None
    if args.secrets_dir is not None:
        if args.zenoh_config is not None or args.keys is not None:
            raise ConfigError("--secrets-dir names the role's --zenoh-config and --keys: give either, not both")
        if args.run_id is not None:
            validate_run_id(args.run_id)
        directory = Path(args.secrets_dir)
        files = await_secrets(directory, args.role, args.connect_timeout, args.run_id)
        args.zenoh_config, args.keys, file_nonce, args.run_id = str(files.config), str(files.keys), files.nonce, \
            files.run_id
        run_id = files.run_id

        def give_up() -> str | None:
            return run_ended(directory, run_id)
    elif args.run_id is None:
        raise ConfigError("--run-id is required (or --secrets-dir DIR, whose run-id file names the run)")
    ring = KeyRing.read(args.keys) if args.keys is not None else None
    if ring is None:
        logging.getLogger(f"rrmpc.{args.role}").warning("no --keys: this role's packets are not authenticated")
    nonce = args.run_nonce or os.environ.get(RUN_NONCE_ENV) or file_nonce
    with RoleRuntime.join(args.role, args.run_id, zenoh_config_from_args(args), args.connect_timeout,
                          ring=ring, give_up=give_up) as rt:
        watch = OrchestratorWatch(rt)
        watch.await_orchestrator(args.orchestrator_timeout)
        info = rt.fetch_scenario(timeout_s=args.orchestrator_timeout)
        check_run(info, args.run_id, nonce)
        registry()  # every system's section is known to the loader
        scn = parse_scenario(info["scenario_toml"])
        system = system_of(scn)
        roles = system.layout(scn).roles
        if args.role not in roles:
            raise ValueError(f"role {args.role} is not part of this '{scn.system}' run (roles: {', '.join(roles)})")
        rt.steps = scn.steps
        rt.use_qos(run_qos(rt.keys, scn.clock))
        if scn.clock == "realtime":
            yield_to_shared_roles(args.role, roles)
            rt.packet_report_hold_s = PACKET_REPORT_HOLD_S
        system.build_node(args.role, rt, scn)
        built = getattr(system, "role_process_built", None)
        if built is not None:
            built(scn)
        warm_up()  # the wire's first-call costs, paid here instead of on the run's first step
        rt.ready()
        rt.serve()
    if give_up is not None:
        linger(Path(args.secrets_dir), args.run_id, args.linger_timeout)


def linger(directory: Path, run_id: str, timeout_s: float) -> None:
    """After the run: wait until its orchestrator has exited (``run-ended``), at most ``timeout_s``.

    The orchestrator still writes the metrics and draws the figures after the roles are
    stopped; a role container that exited first would make ``compose up
    --exit-code-from orchestrator`` (which implies ``--abort-on-container-exit``) stop the
    orchestrator's container before it is done. So a role started with ``--secrets-dir``
    leaves only once the orchestrator's entry point wrote ``run-ended``, and a moment
    later, so that the orchestrator's container is the first to exit.

    Parameters
    ----------
    directory : Path
        The run's secrets directory.
    run_id : str
        The run.
    timeout_s : float
        The longest wait (the orchestrator may have died without a word).
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if run_ended(directory, run_id) is not None:
            time.sleep(_LINGER_AFTER_S)
            return
        time.sleep(_SECRETS_POLL_S * 2)
    log.warning("the orchestrator of run %s did not exit within %g s of the run's end; exiting", run_id, timeout_s)


def _parser() -> argparse.ArgumentParser:
    parser = role_arg_parser("rrmpc.orchestrator.role", "One role of a run (plant, attacker or a controller).",
                             run_id_required=False)
    parser.add_argument("--role", required=True, help="plant, attacker, controller/auv, controller/veh/<i>, ...")
    parser.add_argument("--keys", help="this role's key ring file of the run (secrets/<role>.keys.json)")
    parser.add_argument("--run-nonce", help=f"the run's nonce (the orchestrator passes it; default ${RUN_NONCE_ENV}, "
                                            f"else the --secrets-dir's {RUN_NONCE_FILE} file)")
    parser.add_argument("--secrets-dir", metavar="DIR",
                        help="the run's secrets directory: --zenoh-config DIR/<role>.json5 and --keys "
                             "DIR/<role>.keys.json ('/' written '_'), waited for up to --connect-timeout s")
    parser.add_argument("--connect-timeout", type=_positive, default=30.0, metavar="S",
                        help="seconds to retry reaching the router (default 30)")
    parser.add_argument("--orchestrator-timeout", type=_positive, default=5.0, metavar="S",
                        help="seconds to wait for the orchestrator on the router (default 5)")
    parser.add_argument("--linger-timeout", type=_positive, default=120.0, metavar="S",
                        help="with --secrets-dir: after the run, wait up to S s for the orchestrator to exit "
                             "(DIR/run-ended), so compose's --exit-code-from orchestrator sees it exit first "
                             "(default 120)")
    return parser


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


if __name__ == "__main__":
    run_role(main, _parser())
