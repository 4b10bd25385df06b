"""The project's habits as tests, as ROS 2 packages run their linters from the test suite.

* ruff: lint (pyflakes, pycodestyle, import order, bugbear, pyupgrade);
* mypy: the package type-checks;
* import-linter: the layers (wire < scenario < models < roles < orchestrator) and no two
  modules of a package importing each other; a copy of the tree with one upward or
  circular import must break the contract, so the check can fail;
* numpydoc: the public API (the modules a system plug-in or a new node builds on) has
  docstrings whose Parameters match the signatures, and Returns where a value is returned.
"""

from __future__ import annotations

import importlib
import inspect
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from numpydoc.docscrape import ClassDoc, FunctionDoc

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PACKAGES = tuple(name for name in tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["package-dir"])  # rrmpc.<folder>
FOLDERS = tuple(p.split(".")[1] for p in PACKAGES)

#: The public API: what a new system (see tests/toy_system.py) or a new node builds on.
PUBLIC_MODULES = (
    "rrmpc.wire.bus",
    "rrmpc.wire.runtime",
    "rrmpc.wire.messages",
    "rrmpc.models.ops",
    "rrmpc.models.integrate",
    "rrmpc.plant.node",
    "rrmpc.attacker.node",
    "rrmpc.agents.node",
    "rrmpc.orchestrator.system",
    "rrmpc.orchestrator.conductor",
    "rrmpc.orchestrator.realtime",
    "rrmpc.orchestrator.harness",
    "rrmpc.orchestrator.sweep_spec",
    "rrmpc.orchestrator.sweep",
    "rrmpc.orchestrator.sweep_figures",
    "rrmpc.scenario.network",
    "rrmpc.orchestrator.netjam",
    "rrmpc.orchestrator.jammer",
    "rrmpc.orchestrator.jam_scores",
)


def _run(cmd: list[str], cwd: Path, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL,
                          **kw)  # type: ignore[call-overload]


def test_ruff_finds_nothing() -> None:
    res = _run([str(BIN / "ruff"), "check", "--output-format", "concise", "."], ROOT)
    assert res.returncode == 0, res.stdout + res.stderr


def test_layer_contracts_hold() -> None:
    res = _run([str(BIN / "lint-imports"), "--no-cache"], ROOT)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr


@pytest.mark.parametrize("where, code", [
    ("agents/_upward.py", "import rrmpc.orchestrator.runner\n"),   # a role imports the orchestrator
    ("models/_upward.py", "import rrmpc.plant.node\n"),            # a model imports a role
    ("plant/_sideways.py", "import rrmpc.agents.node\n"),          # a role imports another role
    ("wire/_cycle.py", "import rrmpc.wire.bus\n"),                 # two modules import each other:
])
def test_layer_contracts_catch_a_violation(tmp_path: Path, where: str, code: str) -> None:
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, tmp_path / "rrmpc" / folder, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "rrmpc" / where).write_text(code)
    if where.startswith("wire/_cycle"):
        bus = tmp_path / "rrmpc" / "wire" / "bus.py"
        bus.write_text(bus.read_text() + "\nfrom rrmpc.wire import _cycle  # noqa: E402,F401\n")
    res = _run([str(BIN / "lint-imports"), "--no-cache"], tmp_path, env={"PYTHONPATH": str(tmp_path), "PATH": ""})
    assert res.returncode != 0, res.stdout[-2000:]
    assert "BROKEN" in res.stdout


def test_package_type_checks(tmp_path: Path) -> None:
    # mypy does not follow setuptools' editable finder: give it the import root as a tree of links.
    for folder in FOLDERS:
        (tmp_path / "rrmpc").mkdir(exist_ok=True)
        (tmp_path / "rrmpc" / folder).symlink_to(ROOT / folder)
    res = _run([str(BIN / "mypy"), "--config-file", str(ROOT / "pyproject.toml"), "--namespace-packages",
                "--explicit-package-bases", "--cache-dir", str(tmp_path / ".mypy_cache"), "-p", "rrmpc"], tmp_path)
    assert res.returncode == 0, res.stdout[-4000:]


def _public_callables(module_name: str) -> list[tuple[str, object]]:
    module = importlib.import_module(module_name)
    found: list[tuple[str, object]] = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module_name:
            continue
        if inspect.isfunction(obj) or inspect.isclass(obj):
            found.append((f"{module_name}.{name}", obj))
    return found


def _parameters(obj: object) -> list[str]:
    target = obj.__init__ if inspect.isclass(obj) else obj  # type: ignore[misc]
    try:
        sig = inspect.signature(target)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return []
    params = list(sig.parameters.values())  # *args and **kwargs are documented as such
    if inspect.isclass(obj) and params and params[0].name == "self":
        params = params[1:]
    return [p.name for p in params]


def _documented(section: list[object]) -> list[str]:
    names: list[str] = []
    for entry in section:
        names += [n.strip().lstrip("*") for n in entry.name.split(",")]  # type: ignore[attr-defined]
    return names


@pytest.mark.parametrize("module_name", PUBLIC_MODULES)
def test_public_api_has_numpydoc_docstrings(module_name: str) -> None:
    problems = []
    for qualname, obj in _public_callables(module_name):
        if not inspect.getdoc(obj):
            problems.append(f"{qualname}: no docstring")
            continue
        if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
            continue  # a protocol documents its members, not a constructor
        if inspect.isclass(obj) and "__dataclass_fields__" in vars(obj):
            continue  # a dataclass's fields are its documented attributes
        doc = ClassDoc(obj) if inspect.isclass(obj) else FunctionDoc(obj)
        wanted = _parameters(obj)
        have = _documented(doc["Parameters"])
        if wanted and sorted(wanted) != sorted(have):
            problems.append(f"{qualname}: Parameters {have} do not match the signature {wanted}")
        if inspect.isfunction(obj):
            ret = inspect.signature(obj).return_annotation
            if ret not in (None, "None", inspect.Signature.empty, "NoReturn") and not doc["Returns"] \
                    and not doc["Yields"]:
                problems.append(f"{qualname}: returns {ret} but has no Returns section")
    assert not problems, "\n".join(problems)
