"""Roles started by hand against ``rrmpc run --launch external``: the secrets directory is all they need.

The orchestrator writes each role's credentials and key ring there, and the run's id and
nonce, so ``--role R --secrets-dir DIR --connect EP`` joins this run and checks it is this
run (no ``--run-id``, ``--run-nonce``, ``--zenoh-config`` or ``--keys`` on the command line).
(``--linger-timeout 1``: a role of a secrets directory waits for ``run-ended``, which the
compose wrapper writes, to exit after its orchestrator; by hand there is none to wait for.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from runs import RRMPC, assert_identical, load_npz, rrmpc

from rrmpc.wire.security import tls_endpoint
from rrmpc.wire.session import free_tcp_endpoint

ROLE = [sys.executable, "-m", "rrmpc.orchestrator.role"]
AUV_ROLES = ("plant", "controller/auv", "attacker")


def test_roles_join_an_external_run_from_its_secrets_directory_alone(tmp_path: Path) -> None:
    out, secrets, listen = tmp_path / "run", tmp_path / "secrets", free_tcp_endpoint()
    orch = subprocess.Popen([*RRMPC, "run", "auv-short-dos", "--steps", "15", "--launch", "external", "--listen", listen,
                             "--secrets-dir", str(secrets), "--out", str(out), "--no-figures", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    roles = [subprocess.Popen([*ROLE, "--role", role, "--mode", "client", "--connect", tls_endpoint(listen),
                               "--secrets-dir", str(secrets), "--linger-timeout", "1"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
             for role in AUV_ROLES]
    try:
        _, orch_err = orch.communicate(timeout=180)
        role_err = [p.communicate(timeout=60)[1] for p in roles]
    finally:
        for p in (orch, *roles):
            if p.poll() is None:
                p.kill()
    assert orch.returncode == 0, orch_err[-2000:]
    assert all(p.returncode == 0 for p in roles), role_err
    assert not any("no --run-nonce given" in err for err in role_err), role_err  # the nonce was checked
    run_id = json.loads((out / "manifest.json").read_text())["run_id"]
    assert (secrets / "run-id").read_text().strip() == run_id
    assert os.stat(secrets / "run-nonce").st_mode & 0o077 == 0
    assert json.loads((out / "metrics.json").read_text())["complete"] is True
    ref = rrmpc("run", "auv-short-dos", "--steps", "15", "--in-process", "--out", str(tmp_path / "ref"),
                "--no-figures", "--quiet")
    assert ref.returncode == 0, ref.stderr
    assert_identical(load_npz(out / "trajectory.npz"), load_npz(tmp_path / "ref" / "trajectory.npz"))
