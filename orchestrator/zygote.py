"""The run's zygote: one process that prepares once what every role process needs, then forks them.

``python -m rrmpc.orchestrator.zygote`` is started by the orchestrator of a local run (see
`rrmpc.orchestrator.runner`, ``$RRMPC_ROLE_START``). It imports the role module, the
built-in systems, NumPy, CasADi and Zenoh once (`PRELOAD`), parses the run's scenario once,
and lets the system warm what its roles will build (`System.warm_role_process`: the fleet's
vehicle designs, one controller NLP per distinct vehicle), and only then forks each role
process on request. A forked role is exactly ``python -m rrmpc.orchestrator.role`` with the
same arguments: it joins the router, fetches the scenario from the orchestrator and checks
it, builds its node and serves; what the zygote prepared is only found ready (the scenario
parsed from the very text the orchestrator serves, an NLP built from the very inputs), so a
run is the same function of scenario and seed as with exec'ed roles. The zygote opens no
Zenoh session and starts no thread of its own before forking.

The protocol is JSON lines: on stdin ``{"scenario_toml": TEXT}`` first (answered
``{"ready": true}`` or ``{"error": LINE}``), then ``{"fork": [ARG, ...], "log": PATH}`` per
role (answered ``{"pid": PID}``); on stdout, besides the answers, ``{"exit": PID, "code":
CODE}`` when a role process ends (negative: the signal). The zygote ends when its stdin
closes (the orchestrator is done or gone); roles still running then end by themselves once
the orchestrator's liveliness token goes.
"""

from __future__ import annotations

import importlib
import json
import os
import queue
import select
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from rrmpc.wire.errors import RunError
from rrmpc.wire.keys import CONTROLLER_PREFIX

#: What the zygote imports before it forks anything: the role module, the built-in systems
#: (their nodes, the models, NumPy, CasADi) and Zenoh.
PRELOAD = ("rrmpc.orchestrator.role", "rrmpc.orchestrator.auv.system", "rrmpc.orchestrator.fleet.system",
           "casadi", "numpy", "zenoh")

#: The module the orchestrator runs as the zygote.
ZYGOTE_MODULE = "rrmpc.orchestrator.zygote"


# ----------------------------------------------------------------------------- the zygote process
def _write(obj: dict[str, Any]) -> None:
    """One protocol line on stdout, unbuffered (nothing is left in a buffer a fork would copy)."""
    data = (json.dumps(obj) + "\n").encode()
    while data:
        data = data[os.write(1, data):]


def _warm(scenario_toml: str) -> None:
    """Parse the run's scenario as its roles will, and let its system prepare its roles' builds."""
    from rrmpc.orchestrator.role import parse_scenario
    from rrmpc.orchestrator.system import registry, system_of

    registry()
    scn = parse_scenario(scenario_toml)
    warm = getattr(system_of(scn), "warm_role_process", None)
    if warm is not None:
        warm(scn)


def _fork_role(argv: list[str], log_path: str) -> int:
    """Fork one role process: its own session, stdout and stderr into ``log_path``, the role's main."""
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        os.setsid()
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.close(devnull)
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        _name_process(argv)
        from rrmpc.orchestrator.role import _parser, main
        from rrmpc.wire.runtime import run_role

        sys.argv = ["rrmpc.orchestrator.role", *argv]
        run_role(main, _parser())
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException as exc:  # noqa: BLE001 -- a forked child must never return into the zygote's loop
        print(f"rrmpc.orchestrator.role: error: {type(exc).__name__}: {exc}", file=sys.stderr)
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001 -- exiting anyway
                pass
        os._exit(code)
    return 0  # not reached


def _name_process(argv: list[str]) -> None:
    """Name the forked process after its role (``/proc/PID/comm``, what ``ps`` and ``top`` show).

    Its command line stays the zygote's: Linux keeps it where the zygote was exec'ed.
    """
    try:
        role = argv[argv.index("--role") + 1]
        import ctypes

        name = "rrmpc " + role.removeprefix(CONTROLLER_PREFIX)
        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
    except (ValueError, IndexError, OSError, AttributeError):
        pass  # a name only: the role runs all the same


def _reap() -> None:
    """Report every role process that ended."""
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        _write({"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def serve() -> int:
    """The zygote's loop (module docstring); returns its exit code."""
    pending = b""
    warmed = False
    failure = None
    try:  # while the orchestrator writes the run's credentials and launches nothing yet
        for name in PRELOAD:
            importlib.import_module(name)
    except Exception as exc:  # noqa: BLE001 -- reported on the first request, in one line
        failure = f"cannot import {name}: {type(exc).__name__}: {exc}"
    while True:
        readable, _, _ = select.select([0], [], [], 0.05)
        _reap()
        if not readable:
            continue
        chunk = os.read(0, 1 << 16)
        if not chunk:
            return 0  # the orchestrator is done or gone
        pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            request = json.loads(line)
            if not warmed:
                try:
                    if failure is None:
                        _warm(request["scenario_toml"])
                except Exception as exc:  # noqa: BLE001 -- reported as one line: the run ends with it
                    failure = f"{type(exc).__name__}: {exc}"
                if failure is not None:
                    _write({"error": failure})
                    return 1
                warmed = True
                _write({"ready": True})
                continue
            _write({"pid": _fork_role([str(a) for a in request["fork"]], str(request["log"]))})


# ----------------------------------------------------------------------------- the orchestrator's side
class Zygote:
    """The orchestrator's handle on its run's zygote process.

    Parameters
    ----------
    scenario_toml : str
        The scenario text the orchestrator serves.
    env : dict of str to str
        The environment of the zygote, hence of every role it forks.
    log_path : Path
        The zygote's own log (stderr; removed at `close` if empty).
    timeout_s : float
        How long the zygote may take to import and warm up.

    Raises
    ------
    RunError
        If the zygote does not get ready within ``timeout_s`` (one line, with its last log line).
    """

    def __init__(self, scenario_toml: str, env: dict[str, str], log_path: Path, timeout_s: float) -> None:
        self.log_path = log_path
        with log_path.open("wb") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", ZYGOTE_MODULE], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=log, env=env, start_new_session=True)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self._stdin: IO[bytes] = self.proc.stdin
        self.exit_codes: dict[int, int] = {}
        self._answers: queue.Queue[dict[str, Any]] = queue.Queue()
        self._changed = threading.Condition()
        self._reader = threading.Thread(target=self._read, args=(self.proc.stdout,), name="zygote", daemon=True)
        self._reader.start()
        answer = self._request({"scenario_toml": scenario_toml}, timeout_s, "to import and warm up")
        if not answer.get("ready"):
            self.close()
            raise RunError(f"the role processes' zygote failed: {answer.get('error')}")

    def _read(self, stdout: IO[bytes]) -> None:
        for line in stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if "exit" in msg:
                with self._changed:
                    self.exit_codes[int(msg["exit"])] = int(msg["code"])
                    self._changed.notify_all()
            else:
                self._answers.put(msg)
        self._answers.put({"error": "the zygote ended"})
        with self._changed:
            self._changed.notify_all()

    def _request(self, obj: dict[str, Any], timeout_s: float, what: str) -> dict[str, Any]:
        try:
            self._stdin.write((json.dumps(obj) + "\n").encode())
            self._stdin.flush()
        except OSError:
            pass  # it ended: the answer below says so
        try:
            return self._answers.get(timeout=timeout_s)
        except queue.Empty:
            raise RunError(f"the role processes' zygote took more than {timeout_s:.0f} s {what}"
                           f"{_last_log_line(self.log_path)}") from None

    def fork(self, argv: Sequence[str], log_path: Path, timeout_s: float = 30.0) -> ForkedRole:
        """Fork one role process with ``argv`` (the arguments of ``python -m rrmpc.orchestrator.role``).

        Parameters
        ----------
        argv : sequence of str
            The role's arguments.
        log_path : Path
            Its log (stdout and stderr; created empty here).
        timeout_s : float
            How long the zygote may take to answer.

        Returns
        -------
        ForkedRole
            The process, as the orchestrator supervises it.
        """
        log_path.write_bytes(b"")
        answer = self._request({"fork": list(argv), "log": str(log_path)}, timeout_s, "to fork a role")
        if "pid" not in answer:
            raise RunError(f"the role processes' zygote failed: {answer.get('error')}"
                           f"{_last_log_line(self.log_path)}")
        return ForkedRole(self, int(answer["pid"]))

    def wait_exit(self, pid: int, timeout_s: float | None) -> int | None:
        """The exit code of role process ``pid`` once known, waiting up to ``timeout_s`` (None: no limit)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._changed:
            while pid not in self.exit_codes:
                left = None if deadline is None else deadline - time.monotonic()
                if (left is not None and left <= 0) or (not self._reader.is_alive() and pid not in self.exit_codes):
                    return self.exit_codes.get(pid)
                self._changed.wait(0.1 if left is None else min(left, 0.1))
            return self.exit_codes[pid]

    def close(self) -> None:
        """End the zygote (its stdin closed; killed if it does not end within 3 s); an empty log is removed."""
        try:
            self._stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        try:
            if self.log_path.stat().st_size == 0:
                self.log_path.unlink()
        except OSError:
            pass


class ForkedRole:
    """A role process forked by the run's `Zygote`, with the part of `subprocess.Popen` the orchestrator uses.

    Parameters
    ----------
    zygote : Zygote
        Its zygote (which reports its exit).
    pid : int
        Its process id (and process group: it starts a session of its own).
    """

    def __init__(self, zygote: Zygote, pid: int) -> None:
        self.zygote, self.pid = zygote, pid

    def poll(self) -> int | None:
        """The exit code (negative: the signal that ended it), or None while it runs."""
        code = self.zygote.exit_codes.get(self.pid)
        if code is None and not self.zygote._reader.is_alive() and not _alive(self.pid):
            return 1  # the zygote is gone, and so is this process: its code is lost
        return code

    def wait(self, timeout: float | None = None) -> int:
        """The exit code once it ended; `subprocess.TimeoutExpired` after ``timeout`` s."""
        code = self.zygote.wait_exit(self.pid, timeout)
        if code is None:
            code = self.poll()
        if code is None:
            raise subprocess.TimeoutExpired(ZYGOTE_MODULE, timeout or 0.0)
        return code


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _last_log_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return f": {lines[-1].strip()}" if lines else ""


if __name__ == "__main__":
    sys.exit(serve())
