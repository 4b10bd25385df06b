"""The built-in scenarios of the CLI (`rrmpc scenarios`), and loading by name or path."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from rrmpc.orchestrator.system import registry
from rrmpc.scenario import Scenario, scenario_from_path, scenario_from_text
from rrmpc.wire.errors import ConfigError

__all__ = ["builtin_names", "load_document", "load_scenario"]


def builtin_names() -> list[str]:
    """The names of the built-in scenario files, sorted."""
    files = resources.files(__name__)
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_document(name_or_path: str) -> tuple[dict[str, Any], Scenario]:
    """The scenario as written (the parsed TOML tree, no defaults filled in) and validated.

    Parameters
    ----------
    name_or_path : str
        A built-in name or a path to a TOML file, as for `load_scenario`.

    Returns
    -------
    tuple of (dict, Scenario)
        The parsed document and the `Scenario` it validates into.
    """
    scn = load_scenario(name_or_path)
    if name_or_path in builtin_names():
        text_ = resources.files(__name__).joinpath(f"{name_or_path}.toml").read_text()
    else:
        text_ = Path(name_or_path).read_text(encoding="utf-8")
    return tomllib.loads(text_), scn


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
