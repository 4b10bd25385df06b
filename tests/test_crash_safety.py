"""Faults that must not corrupt a run: a killed orchestrator, a hung role, a role started for another run.

* SIGKILL of the orchestrator: every role ends by itself (the orchestrator's liveliness
  token is gone) and ``rrmpc summarise`` rebuilds the recording up to the last flushed
  step, bit for bit equal to a clean run's prefix.
* A SIGSTOPped controller in lockstep: the run ends within the phase timeout naming it.
* A role joins only the run it was started for (run nonce), and fails fast with one line
  when there is no orchestrator.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rrmpc.orchestrator.events import STEPS_FILE, StepLog, read_steps
from rrmpc.orchestrator.harness import run_in_process
from rrmpc.orchestrator.scenarios import load_scenario
from rrmpc.wire.bus import ZenohBus
from rrmpc.wire.keys import ROLE_ORCHESTRATOR, Keys
from rrmpc.wire.packets import decode_control, encode_control
from rrmpc.wire.session import free_tcp_endpoint, zenoh_config
from tests.runs import RRMPC, assert_identical, load_npz, rrmpc

ROLE = [sys.executable, "-m", "rrmpc.orchestrator.role"]


def _alive(pid: int) -> bool:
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


def _wait_for_steps(out: Path, n: int, proc: subprocess.Popen[str], timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    steps = out / STEPS_FILE
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended early with code {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}")
        if steps.exists() and steps.read_text().count("\n") >= n:
            return
        time.sleep(0.1)
    pytest.fail(f"the run never reached step {n}")


def _role_pids(out: Path) -> dict[str, int]:
    roles = json.loads((out / "manifest.json").read_text())["roles"]
    return {role: entry["pid"] for role, entry in roles.items() if role != ROLE_ORCHESTRATOR}


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """A lockstep 300-step AUV run whose orchestrator is SIGKILLed after step 40."""
    out = tmp_path_factory.mktemp("crash") / "killed"
    proc = subprocess.Popen([*RRMPC, "run", "auv-nominal", "--steps", "300", "--out", str(out), "--no-figures",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    pids: dict[str, int] = {}
    try:
        _wait_for_steps(out, 40, proc)
        pids = _role_pids(out)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        t_killed = time.monotonic()
        deadline = t_killed + 5.0
        while time.monotonic() < deadline and any(_alive(p) for p in pids.values()):
            time.sleep(0.05)
        gone_after = time.monotonic() - t_killed
        survivors = [role for role, pid in pids.items() if _alive(pid)]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for pid in pids.values():  # never leave an orphan behind, whatever the assertions say
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert not survivors, f"roles alive 5 s after the orchestrator was killed: {survivors}"
    return out, gone_after


@pytest.mark.slow
def test_killed_orchestrator_takes_its_roles_with_it(killed_run: tuple[Path, float]) -> None:
    out, gone_after = killed_run
    assert gone_after < 5.0
    assert not (out / "metrics.json").exists()  # the orchestrator never finished
    for log in (out / "logs").glob("*.log"):
        text = log.read_text()
        assert "the orchestrator of run" in text and "is gone" in text, (log.name, text[-500:])
        assert "Traceback" not in text


@pytest.mark.slow
def test_summarise_rebuilds_the_flushed_prefix_bit_for_bit(killed_run: tuple[Path, float]) -> None:
    out, _ = killed_run
    flushed = len(list(read_steps(out / STEPS_FILE)))
    assert 40 <= flushed < 300
    result = rrmpc("summarise", str(out))
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["summarised"] is True
    assert metrics["completed_steps"] == metrics["steps"] == flushed
    rebuilt = load_npz(out / "trajectory.npz")
    clean = run_in_process(load_scenario(str(out / "scenario.toml"))).arrays()
    prefix = {key: (value if key == "edges" else value[: flushed + 1] if key in ("t", "x") else value[:flushed])
              for key, value in clean.items()}
    assert_identical(rebuilt, prefix)
    # A second summarise refuses to overwrite (bad input, exit 2) unless forced.
    again = rrmpc("summarise", str(out))
    assert again.returncode == 2 and again.stderr.count("\n") == 1
    assert rrmpc("summarise", str(out), "--force").returncode == 0


def test_summarise_bad_input_is_one_line(tmp_path: Path) -> None:
    result = rrmpc("summarise", str(tmp_path))
    assert result.returncode == 2 and result.stderr.startswith("rrmpc: error:") and result.stderr.count("\n") == 1
    (tmp_path / "scenario.toml").write_text(load_scenario("auv-nominal").to_toml())
    (tmp_path / STEPS_FILE).write_text('{"k": 0, "done": [[')  # torn first line: nothing flushed
    result = rrmpc("summarise", str(tmp_path))
    assert result.returncode == 2 and "no recorded step" in result.stderr


def test_step_log_stops_at_a_torn_line(tmp_path: Path) -> None:
    log = StepLog(tmp_path / STEPS_FILE)
    body = {"k": 0, "phase": "actuate", "sent": {}, "record": {"x": [0.1, float("nan"), 1e300, -0.0]}}
    log.write(0, {("plant", "actuate"): body}, {"auv/ca"})
    log.write(1, {("plant", "actuate"): body}, set())
    log.close()
    with (tmp_path / STEPS_FILE).open("a") as f:
        f.write('{"k": 2, "done": [["plant", "act')
    steps = list(read_steps(tmp_path / STEPS_FILE))
    assert [s[0] for s in steps] == [0, 1]
    k, done, dropped, _, links = steps[0]
    assert links == {}
    assert dropped == {"auv/ca"} and list(done) == [("plant", "actuate")]
    x = done[("plant", "actuate")]["record"]["x"]
    assert x[0] == 0.1 and np.isnan(x[1]) and x[2] == 1e300 and np.signbit(x[3])


@pytest.mark.slow
def test_stopped_controller_ends_the_run_within_the_phase_timeout(tmp_path: Path) -> None:
    out = tmp_path / "stopped"
    proc = subprocess.Popen([*RRMPC, "run", "auv-nominal", "--steps", "3000", "--out", str(out), "--no-figures",
                             "--quiet", "--phase-timeout", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    pid = None
    try:
        _wait_for_steps(out, 20, proc)
        pid = _role_pids(out)["controller/auv"]
        os.kill(pid, signal.SIGSTOP)
        _, stderr = proc.communicate(timeout=120)  # a hang fails here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 1
    lines = [ln for ln in stderr.splitlines() if ln.startswith("rrmpc: error:")]
    assert len(lines) == 1, stderr
    # The phase timeout (2 s), not Zenoh's lease (10 s), ends it, and names the stopped role.
    assert "timed out after 2 s" in lines[0] and "still waiting on controller/auv" in lines[0], lines[0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and "controller/auv" in metrics["error"]
    assert metrics["steps"] == len(list(read_steps(out / STEPS_FILE))) >= 20


def test_phase_timeout_flag_is_checked() -> None:
    result = rrmpc("run", "auv-nominal", "--phase-timeout", "0", "--steps", "2")
    assert result.returncode == 2 and "--phase-timeout" in result.stderr and result.stderr.count("\n") == 1


# ---------------------------------------------------------------------- joining the right run
class FakeOrchestrator:
    """A router serving a scenario reply for run ``run_id`` with nonce ``nonce`` (and its token)."""

    def __init__(self, run_id: str, nonce: str, token: bool = True) -> None:
        self.endpoint = free_tcp_endpoint()
        self.keys = Keys(run_id)
        self.bus = ZenohBus(zenoh_config(mode="router", listen=[self.endpoint]), connect_timeout_s=0.0)
        if token:
            self.bus.declare_token(self.keys.alive(ROLE_ORCHESTRATOR))
        scn = load_scenario("auv-nominal").with_overrides(steps=5)
        reply = {"scenario_toml": scn.to_toml(), "run_id": run_id, "run_nonce": nonce}
        self.bus.serve(self.keys.scenario(), encode_control("scenario", reply, run_id))
        self.status: list[tuple[str, str]] = []
        self.bus.subscribe(self.keys.status_all(), self._on_status)

    def _on_status(self, key: str, payload: bytes) -> None:
        self.status.append((self.keys.role_from_status_key(key), decode_control(payload, self.keys.run_id)[0]))

    def role(self, *extra: str) -> subprocess.Popen[str]:
        return subprocess.Popen([*ROLE, "--role", "attacker", "--run-id", self.keys.run_id, "--mode", "client",
                                 "--connect", self.endpoint, "--connect-timeout", "20", *extra],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str]:
    try:
        _, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, stderr


def test_role_refuses_a_run_it_was_not_started_for() -> None:
    fake = FakeOrchestrator("same-id", nonce="a" * 32)
    try:
        code, stderr = _finish(fake.role("--run-nonce", "b" * 32))
    finally:
        fake.bus.close()
    assert code == 2, stderr
    errors = [ln for ln in stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "run nonce mismatch" in errors[0], stderr
    assert not any(kind == "ready" for _, kind in fake.status)  # it never joined


def test_role_without_orchestrator_fails_fast() -> None:
    fake = FakeOrchestrator("lonely", nonce="a" * 32, token=False)  # a router, but no orchestrator token
    try:
        code, stderr = _finish(fake.role("--run-nonce", "a" * 32, "--orchestrator-timeout", "1"))
    finally:
        fake.bus.close()
    assert code == 2, stderr
    errors = [ln for ln in stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and "no orchestrator of run lonely" in errors[0], stderr


def test_role_ends_when_the_orchestrator_token_goes() -> None:
    fake = FakeOrchestrator("goner", nonce="c" * 32)
    proc = fake.role("--run-nonce", "c" * 32)
    try:
        deadline = time.monotonic() + 120
        while ("attacker", "ready") not in fake.status:  # the nonce matched: it joined
            if time.monotonic() > deadline or proc.poll() is not None:
                pytest.fail(f"the role never became ready (code {proc.poll()})")
            fake.bus.dispatch(0.1)
    finally:
        fake.bus.close()  # the token goes with the router's session
    code, stderr = _finish(proc)
    assert code == 3, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "WARNING" not in ln and "INFO" not in ln]
    assert len(lines) == 1 and "the orchestrator of run goner is gone" in lines[0], stderr
