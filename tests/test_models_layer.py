"""The models layer sits below the roles: models/ imports no role, agents/ never imports the
plant, plant/ never imports the agents."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(folder: str) -> set[tuple[str, str]]:
    found = set()
    for path in sorted((ROOT / folder).glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add((path.name, node.module))
            elif isinstance(node, ast.Import):
                found.update((path.name, alias.name) for alias in node.names)
    return found


@pytest.mark.parametrize(
    ("folder", "forbidden"),
    [
        ("models", ("rrmpc.plant", "rrmpc.agents", "rrmpc.attacker", "rrmpc.orchestrator")),
        ("agents", ("rrmpc.plant",)),
        ("plant", ("rrmpc.agents",)),
    ],
)
def test_no_upward_or_sideways_imports(folder: str, forbidden: tuple[str, ...]) -> None:
    bad = sorted((name, mod) for name, mod in _imported_modules(folder)
                 if any(mod == f or mod.startswith(f + ".") for f in forbidden))
    assert not bad, f"{folder}/ imports {bad}"
