"""`pip install .` into a fresh venv: one import root, no clash with the PyPI package `agents`.

The PyPI distribution `agents` (TensorFlow Agents) installs a top-level package named
`agents`; rrmpc installs every folder under `rrmpc.` only, so both stay resolvable side by
side. (Importing the PyPI package itself needs TensorFlow, which this test does not install:
it checks that `agents` resolves to that package's own files, untouched.)
"""

from __future__ import annotations

import json
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_install_beside_the_pypi_agents_package(tmp_path: Path) -> None:
    venv.EnvBuilder(with_pip=True).create(tmp_path / "venv")
    py = str(tmp_path / "venv" / "bin" / "python")

    def pip(*args: str) -> None:
        res = subprocess.run([py, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *args],
                             capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stderr[-3000:]

    pip(str(ROOT))
    pip("--no-deps", "agents==1.4.0")
    probe = (
        "import importlib.util, json, pathlib, importlib.metadata as md\n"
        "import rrmpc.agents.auv_mpc, rrmpc.orchestrator.harness\n"
        "spec = importlib.util.find_spec('agents')\n"
        "files = [str(f) for f in md.distribution('rrmpc').files]\n"
        "print(json.dumps({'agents': spec.origin, 'agents_doc': pathlib.Path(spec.origin).read_text(),\n"
        "                  'rrmpc_agents': rrmpc.agents.__file__, 'top': sorted({f.split('/')[0] for f in files})}))\n"
    )
    res = subprocess.run([py, "-c", probe], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    found = json.loads(res.stdout)
    assert "TensorFlow agents" in found["agents_doc"]           # the PyPI package, its own files
    assert "/site-packages/rrmpc/agents/" in found["rrmpc_agents"]
    assert [t for t in found["top"] if not t.startswith(("rrmpc", "..", "bin"))] == [], found["top"]
