"""Bad input never gives a traceback or a wrong run: exit code 2 and one line naming the problem.

Issue acceptance: an unknown scenario key, a wrong type, a missing file, a bad flag each
give a one-line reason on stderr (``rrmpc: error: ...``) and exit code 2, and no run
directory is filled in. Every case is checked twice: fast, through
``rrmpc.scenario.scenario_from_text`` (or ``load_scenario``), and end to end through
the real CLI as a subprocess (``python -m orchestrator``).
"""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from rrmpc.orchestrator.scenarios import builtin_names, load_scenario
from rrmpc.scenario import scenario_from_text
from rrmpc.wire.errors import ConfigError

RRMPC = [sys.executable, "-m", "rrmpc.orchestrator"]
TIMEOUT_S = 180

BASE = '[scenario]\nsystem = "auv"\n'
RULE = '[[attack.rules]]\nedges = ["auv/ca"]\nkind = "intervals"\nintervals = [[5, 2]]\n'

# (id, TOML text, a substring the one-line message must contain)
TOML_CASES: list[tuple[str, str, str]] = [
    ("invalid-toml-syntax", BASE + "steps = = 3\n", "invalid TOML"),
    ("invalid-toml-unclosed", BASE + "[auv\n", "invalid TOML"),
    ("no-scenario-table", '[auv]\ninitial_state = [0, 0, 0, 5, 0, 0]\n', "scenario"),
    ("missing-system", "[scenario]\nsteps = 10\n", "scenario.system"),
    ("unknown-system", '[scenario]\nsystem = "boat"\n', "scenario.system"),
    ("unknown-key-top-level", "bogus = 1\n" + BASE, "unknown key 'bogus'"),
    ("unknown-table-top-level", BASE + "[bogus]\nx = 1\n", "unknown key 'bogus'"),
    ("unknown-key-scenario", BASE + "bogus = 1\n", "scenario: unknown key 'bogus'"),
    ("unknown-key-auv", BASE + "[auv]\nbogus = 1\n", "auv: unknown key 'bogus'"),
    ("unknown-key-auv-mpc", BASE + "[auv.mpc]\nbogus = 1\n", "auv.mpc: unknown key 'bogus'"),
    ("unknown-key-reference", BASE + '[auv]\nreference = { kind = "circle", amplitude_m = 1.0 }\n',
     "unknown key 'amplitude_m'"),
    ("unknown-key-disturbance", BASE + "[auv.disturbance]\nz = { amplitude = 1.0 }\n",
     "auv.disturbance: unknown key 'z'"),
    ("unknown-key-attack-rule", BASE + RULE + "bogus = 1\n", "unknown key 'bogus'"),
    ("unknown-key-attack", BASE + "[attack]\nbogus = 1\n", "attack: unknown key 'bogus'"),
    ("steps-string", BASE + 'steps = "600"\n', "scenario.steps"),
    ("steps-bool", BASE + "steps = true\n", "scenario.steps"),
    ("steps-float", BASE + "steps = 600.0\n", "scenario.steps"),
    ("seed-float", BASE + "seed = 1.5\n", "scenario.seed"),
    ("seed-negative", BASE + "seed = -1\n", "scenario.seed"),
    ("initial-state-5-entries", BASE + "[auv]\ninitial_state = [1, 2, 3, 4, 5]\n", "auv.initial_state"),
    ("initial-state-string-inside", BASE + '[auv]\ninitial_state = [1, 2, 3, 4, 5, "a"]\n', "auv.initial_state"),
    ("initial-state-nan", BASE + "[auv]\ninitial_state = [nan, 0, 0, 5, 0, 0]\n", "auv.initial_state"),
    ("initial-state-not-list", BASE + '[auv]\ninitial_state = "origin"\n', "auv.initial_state"),
    ("reference-kind-spiral", BASE + '[auv]\nreference = { kind = "spiral" }\n', "auv.reference.kind"),
    ("reference-not-table", BASE + "[auv]\nreference = 3\n", "auv.reference"),
    ("formulation-unknown", BASE + '[auv]\nformulation = "magic"\n', "auv.formulation"),
    ("clock-unknown", BASE + 'clock = "bogus"\n', "scenario.clock"),
    ("method-unknown", BASE + 'method = "bogus"\n', "scenario.method"),
    ("sample-period-inf", BASE + "[auv]\nsample_period_s = inf\n", "auv.sample_period_s"),
    ("steps-zero", BASE + "steps = 0\n", "scenario.steps"),
    ("steps-negative", BASE + "steps = -5\n", "scenario.steps"),
    ("xi-above-one", BASE + "[auv.mpc]\nxi = 1.5\n", "auv.mpc.xi"),
    ("horizon-zero", BASE + "[auv.mpc]\nhorizon_steps = 0\n", "auv.mpc.horizon_steps"),
    ("q-diag-negative", BASE + "[auv.mpc]\nq_diag = [1, 1, 1, 1, 1, -1]\n", "auv.mpc.q_diag"),
    ("reference-negative-amplitude", BASE + '[auv]\nreference = { kind = "sine", amplitude_m = -1.0 }\n',
     "auv.reference.amplitude_m"),
    ("disturbance-negative-amplitude", BASE + "[auv.disturbance.x]\namplitude = -0.5\n",
     "auv.disturbance.x.amplitude"),
    ("rule-edge-auv-xx", BASE + RULE.replace('"auv/ca"', '"auv/xx"'), "'auv/xx'"),
    ("rule-edge-fleet-on-auv", BASE + RULE.replace('"auv/ca"', '"1->2"'), "'1->2'"),
    ("rule-edges-empty", BASE + RULE.replace('["auv/ca"]', "[]"), "edges"),
    ("rule-edges-not-strings", BASE + RULE.replace('["auv/ca"]', "[1]"), "edges"),
    ("rule-missing-kind", BASE + '[[attack.rules]]\nedges = ["auv/ca"]\n', "kind"),
    ("rule-unknown-kind", BASE + RULE.replace('"intervals"\n', '"laser"\n', 1), "laser"),
    ("rule-interval-negative", BASE + RULE.replace("[[5, 2]]", "[[-5, 2]]"), "intervals"),
    ("rule-interval-string", BASE + RULE.replace("[[5, 2]]", '[[5, "a"]]'), "intervals"),
    ("rule-bernoulli-p", BASE + '[[attack.rules]]\nedges = ["auv/ca"]\nkind = "bernoulli"\np = 1.5\n', "'p'"),
    ("rules-not-array", BASE + "[attack]\nrules = 3\n", "attack.rules"),
    ("realtime-unknown-key", BASE + "[realtime]\nfoo = 1\n", "realtime: unknown key 'foo'"),
    ("realtime-degraded-share", BASE + "[realtime]\ndegraded_share = 2\n", "degraded_share"),
    ("realtime-send-margin", BASE + "[realtime]\nsend_margin_s = -0.1\n", "send_margin_s"),
]
TOML_IDS = [c[0] for c in TOML_CASES]


# ----------------------------------------------------------------------------- helpers
def rrmpc(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*RRMPC, *args], capture_output=True, text=True, timeout=TIMEOUT_S,
                          stdin=subprocess.DEVNULL, cwd=cwd)


def assert_one_line_error(res: subprocess.CompletedProcess[str], *needles: str) -> str:
    """Exit 2, stderr is exactly one `rrmpc: error:` line containing every needle, no traceback."""
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    assert res.returncode == 2, f"exit {res.returncode}; stderr: {res.stderr!r}"
    lines = res.stderr.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}: {res.stderr!r}"
    line = lines[0]
    assert line.startswith("rrmpc: error: "), line
    assert len(line) > len("rrmpc: error: ") + 10, line
    for needle in needles:
        assert needle in line, f"{needle!r} not in {line!r}"
    return line


def assert_no_run(out: Path) -> None:
    """Bad input must not leave a (wrong) run behind."""
    for name in ("metrics.json", "trajectory.npz", "manifest.json"):
        assert not (out / name).exists(), f"{name} was written for bad input"


# ----------------------------------------------------------------------------- pure validation
def test_cli_version_names_the_installed_distribution() -> None:
    from importlib.metadata import version

    res = rrmpc("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"rrmpc {version('rrmpc')}", res


@pytest.mark.parametrize("text,needle", [c[1:] for c in TOML_CASES], ids=TOML_IDS)
def test_scenario_from_text_rejects(text: str, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_text(text, "case.toml")
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert needle in msg, msg
    assert not msg.startswith(":"), msg  # the location is named, never empty


def test_minimal_scenario_is_accepted() -> None:
    """The control for the cases above: BASE alone (and with a rule) is a valid scenario."""
    scn = scenario_from_text(BASE + RULE, "ok.toml")
    assert scn.system == "auv" and scn.steps == 600 and scn.seed == 1
    assert scn.attack_rules[0]["edges"] == ["auv/ca"]


@pytest.mark.parametrize("overrides,needle", [
    ({"steps": 0}, "scenario.steps"),
    ({"steps": "10"}, "scenario.steps"),
    ({"seed": -1}, "scenario.seed"),
    ({"seed": 1.5}, "scenario.seed"),
    ({"method": "bogus"}, "scenario.method"),
    ({"clock": "bogus"}, "scenario.clock"),
], ids=lambda v: str(v))
def test_overrides_are_validated(overrides: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_scenario("auv-nominal").with_overrides(**overrides)


def test_load_scenario_unknown_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown scenario 'no-such-scenario'"):
        load_scenario("no-such-scenario")
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario(str(tmp_path / "missing.toml"))
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(str(tmp_path / "dir.toml"))
    (tmp_path / "latin1.toml").write_bytes(b"\xff\xfe" + BASE.encode())
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_scenario(str(tmp_path / "latin1.toml"))


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_round_trip(name: str) -> None:
    """load -> to_toml() -> parse gives the same resolved data (and the same text again)."""
    scn = load_scenario(name)
    text = scn.to_toml()
    again = scenario_from_text(text, f"{name} dumped")
    assert again.data == scn.data
    assert again.to_toml() == text
    # Overrides survive the round trip too (this is what every role process receives).
    over = scn.with_overrides(steps=7, seed=3, clock="realtime")
    assert scenario_from_text(over.to_toml(), "over").data == over.data


def test_builtins_include_the_thesis_scenarios() -> None:
    assert {"auv-nominal", "auv-short-dos", "auv-long-dos"} <= set(builtin_names())


# ----------------------------------------------------------------------------- the CLI
def test_cli_scenarios_lists_builtins() -> None:
    res = rrmpc("scenarios")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    names = {line.split()[0] for line in res.stdout.splitlines() if line.strip()}
    assert {"auv-nominal", "auv-short-dos", "auv-long-dos"} <= names


@pytest.mark.parametrize("text,needle", [c[1:] for c in TOML_CASES], ids=TOML_IDS)
def test_cli_rejects_bad_scenario_file(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    # --in-process --steps 2: if validation wrongly passed, the accidental run stays tiny.
    res = rrmpc("run", str(path), "--out", str(out), "--in-process", "--steps", "2", "--no-figures", "--quiet")
    assert_one_line_error(res, needle)
    assert_no_run(out)


def _cli_cases(tmp: Path) -> dict[str, tuple[list[str], tuple[str, ...]]]:
    """id -> (argv after `rrmpc`, needles). Files the cases need are created in tmp."""
    a_file = tmp / "a-file"
    a_file.write_text("not a directory\n")
    (tmp / "latin1.toml").write_bytes(b"\xff\xfe" + BASE.encode())
    (tmp / "dir.toml").mkdir()
    out = str(tmp / "out")
    quick = ["--no-figures", "--quiet"]
    return {
        "unknown-scenario": (["run", "no-such-scenario", "--out", out, *quick], ("unknown scenario 'no-such-scenario'",)),
        "missing-toml": (["run", str(tmp / "missing.toml"), "--out", out, *quick], ("scenario file not found",)),
        "missing-path-no-suffix": (["run", str(tmp / "nope" / "x"), "--out", out, *quick], ("not found",)),
        "toml-is-directory": (["run", str(tmp / "dir.toml"), "--out", out, *quick], ("not found",)),
        "toml-not-utf8": (["run", str(tmp / "latin1.toml"), "--out", out, *quick], ("not UTF-8",)),
        "bad-method": (["run", "auv-nominal", "--method", "bogus", "--out", out, *quick], ("scenario.method", "bogus")),
        "steps-zero": (["run", "auv-nominal", "--steps", "0", "--out", out, *quick], ("--steps", "0")),
        "steps-negative": (["run", "auv-nominal", "--steps", "-3", "--out", out, *quick], ("--steps",)),
        "seed-negative": (["run", "auv-nominal", "--seed", "-1", "--out", out, *quick], ("--seed",)),
        "out-is-file": (["run", "auv-nominal", "--out", str(a_file), "--steps", "2", *quick], ("--out", "not a directory")),
        "out-below-file": (["run", "auv-nominal", "--out", str(a_file / "sub"), "--steps", "2", *quick], ("--out",)),
        "in-process-realtime": (["run", "auv-nominal", "--in-process", "--clock", "realtime", "--out", out, *quick],
                                ("--in-process",)),
        "bad-run-id": (["run", "auv-nominal", "--run-id", "bad id!", "--steps", "2", "--out", out, *quick],
                       ("--run-id",)),
        "bad-listen": (["run", "auv-nominal", "--listen", "garbage", "--steps", "2", "--out", out, *quick],
                       ("--listen",)),
        "compare-bad-method": (["compare", "auv-nominal", "--methods", "proposed,bogus", "--out", out, *quick],
                               ("scenario.method", "bogus")),
        "compare-no-methods": (["compare", "auv-nominal", "--methods", ",", "--out", out, *quick], ("--methods",)),
        "compare-duplicate-method": (["compare", "auv-nominal", "--methods", "standard,standard", "--out", out,
                                      *quick], ("--methods", "twice")),
        "compare-unknown-scenario": (["compare", "nope", "--methods", "proposed", "--out", out, *quick],
                                     ("unknown scenario 'nope'",)),
    }


CLI_IDS = ["unknown-scenario", "missing-toml", "missing-path-no-suffix", "toml-is-directory", "toml-not-utf8",
           "bad-method", "steps-zero", "steps-negative", "seed-negative", "out-is-file", "out-below-file",
           "in-process-realtime", "bad-run-id", "bad-listen", "compare-bad-method", "compare-no-methods",
           "compare-duplicate-method", "compare-unknown-scenario"]


@pytest.mark.parametrize("case", CLI_IDS)
def test_cli_rejects_bad_flags_and_paths(tmp_path: Path, case: str) -> None:
    cases = _cli_cases(tmp_path)
    assert sorted(cases) == sorted(CLI_IDS)
    argv, needles = cases[case]
    res = rrmpc(*argv, cwd=tmp_path)
    assert_one_line_error(res, *needles)
    assert_no_run(tmp_path / "out")
    assert not (tmp_path / "runs").exists(), "a default run directory was created for bad input"


def test_cli_listen_port_in_use_is_one_line(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        out = tmp_path / "out"
        res = rrmpc("run", "auv-nominal", "--steps", "2", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(out),
                    "--no-figures", "--quiet")
    assert_one_line_error(res, "zenoh session", str(port))
    assert_no_run(out)


@pytest.mark.parametrize("argv,needle", [
    (["run", "auv-nominal", "--clock", "bogus"], "--clock"),
    (["run", "auv-nominal", "--steps", "x"], "--steps"),
    (["run", "auv-nominal", "--seed", "1.5"], "--seed"),
    (["run", "auv-nominal", "--launch", "moon"], "--launch"),
    (["run"], "scenario"),
    (["frobnicate"], "frobnicate"),
    ([], "required"),
], ids=["clock-bogus", "steps-not-int", "seed-not-int", "launch-bogus", "run-no-scenario", "unknown-command",
        "no-command"])
def test_cli_argparse_errors_have_no_traceback(tmp_path: Path, argv: list[str], needle: str) -> None:
    """argparse's own format (usage + one `error:` line), exit 2, never a traceback."""
    res = rrmpc(*argv, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    lines = res.stderr.strip().splitlines()
    assert lines and lines[0].startswith("usage: rrmpc"), res.stderr
    errors = [ln for ln in lines if "error:" in ln]
    assert len(errors) == 1 and errors[0] == lines[-1], res.stderr
    assert errors[0].startswith("rrmpc") and needle in errors[0], errors[0]
    assert not (tmp_path / "runs").exists()


def test_cli_good_file_runs(tmp_path: Path) -> None:
    """The control for the file cases: the same minimal file with a rule runs to the end."""
    path = tmp_path / "ok.toml"
    path.write_text(BASE + RULE)
    out = tmp_path / "out"
    res = rrmpc("run", str(path), "--out", str(out), "--in-process", "--steps", "8", "--no-figures", "--quiet")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    assert (out / "metrics.json").exists() and (out / "trajectory.npz").exists()
