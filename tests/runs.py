"""Helpers shared by the process-level tests: run the CLI, load and compare recordings, watch role processes."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

import rrmpc.agents.build as build
from rrmpc.orchestrator.events import STEPS_FILE
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.wire.keys import ROLE_ORCHESTRATOR

RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]


def rrmpc(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """`rrmpc ARGS` as a subprocess, no stdin, output captured."""
    return subprocess.run([*RRMPC, *args], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def in_process_with(monkeypatch: pytest.MonkeyPatch, scn: Any, builder: str, **changes: Any) -> dict[str, np.ndarray]:
    """The arrays of ``scn`` run in process with the configs `rrmpc.agents.build.<builder>` returns
    changed by ``changes`` (`dataclasses.replace`), the builder restored afterwards."""
    original = getattr(build, builder)
    with monkeypatch.context() as m:
        m.setattr(build, builder, lambda *a, **k: dataclasses.replace(original(*a, **k), **changes))
        return run_in_process(scn).arrays()


def assert_identical(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Same arrays, dtypes, shapes and bits (NaN equal to NaN)."""
    assert sorted(a) == sorted(b)
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert a[key].shape == b[key].shape, key
        assert np.array_equal(a[key], b[key], equal_nan=a[key].dtype.kind == "f"), f"{key} differs"


def open_zenoh(conf: dict[str, Any]) -> zenoh.Session:
    """A Zenoh session from a configuration given as a dict (e.g. a role's json5 file, parsed)."""
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie awaiting its reaper counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def wait_for_steps(out: Path, n: int, proc: subprocess.Popen[str], timeout_s: float = 180.0) -> None:
    """Wait until the run in ``out`` has flushed ``n`` steps; fail if it ends first."""
    deadline = time.monotonic() + timeout_s
    steps = out / STEPS_FILE
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended early with code {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}")
        if steps.exists() and steps.read_text().count("\n") >= n:
            return
        time.sleep(0.1)
    pytest.fail(f"the run never reached step {n}")


def role_pids(out: Path) -> dict[str, int]:
    """The pid of every role of the run in ``out``, from its manifest."""
    roles = json.loads((out / "manifest.json").read_text())["roles"]
    return {role: entry["pid"] for role, entry in roles.items() if role != ROLE_ORCHESTRATOR}
