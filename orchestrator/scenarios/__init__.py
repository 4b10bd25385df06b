"""The built-in scenarios of the CLI (`rrmpc scenarios`), and loading by name or path."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from rrmpc.orchestrator.system import registry
from rrmpc.scenario import Scenario, scenario_from_path, scenario_from_text
from rrmpc.wire.errors import ConfigError

__all__ = ["builtin_names", "load_scenario"]


def builtin_names() -> list[str]:
    """The names of the built-in scenario files, sorted."""
    files = resources.files(__name__)
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name (see `rrmpc scenarios`) or a path to a TOML file, of any registered system."""
    registry()  # every system's section is known to the loader
    path = Path(name_or_path)
    if name_or_path in builtin_names():
        text_ = resources.files(__name__).joinpath(f"{name_or_path}.toml").read_text()
        return scenario_from_text(text_, f"built-in scenario '{name_or_path}'")
    if path.suffix == ".toml" or path.exists() or "/" in name_or_path:
        return scenario_from_path(name_or_path)
    raise ConfigError(f"unknown scenario '{name_or_path}' (built-ins: {', '.join(builtin_names())}; or give a .toml path)")
