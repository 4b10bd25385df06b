"""Scenario files: loading, strict validation, defaults (the thesis's), and the resolved dump.

A scenario is a TOML file (DESIGN.md section 5). Every key is checked once, here, at the
edge: an unknown key, a wrong type or an out-of-range value raises `ConfigError` with a
one-line message naming the key. Defaults are the thesis's values (section 2.4).

Every role process reads the same resolved scenario (served by the orchestrator over the
control plane), so this module is pure configuration code: no runtime state.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from rrmpc.wire.errors import ConfigError, ScheduleError


SYSTEMS = ("auv", "fleet")
CLOCKS = ("lockstep", "realtime")
AUV_METHODS = ("proposed", "proposed-tau", "standard")
FLEET_METHODS = ("proposed", "robust-only", "standard", "fused")
TOPOLOGIES = ("explicit", "line", "ring", "random")
FORMULATIONS = ("force", "tau")

# ----------------------------------------------------------------------------- checkers
Check = Callable[[str, Any], Any]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return (isinstance(v, (int, float)) and not isinstance(v, bool)) and math.isfinite(v)


def integer(lo: int | None = None, hi: int | None = None) -> Check:
    def check(key: str, v: Any) -> int:
        if not _is_int(v):
            raise ConfigError(f"{key}: expected an integer, got {type(v).__name__} {v!r}")
        if lo is not None and v < lo or hi is not None and v > hi:
            raise ConfigError(f"{key}: {v} is out of range [{lo}, {hi if hi is not None else 'inf'}]")
        return v

    return check


def number(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False) -> Check:
    def check(key: str, v: Any) -> float:
        if not _is_num(v):
            raise ConfigError(f"{key}: expected a finite number, got {type(v).__name__} {v!r}")
        if lo is not None and (v < lo or (open_lo and v == lo)):
            raise ConfigError(f"{key}: {v} must be {'>' if open_lo else '>='} {lo}")
        if hi is not None and v > hi:
            raise ConfigError(f"{key}: {v} must be <= {hi}")
        return float(v)

    return check


def choice(*options: str) -> Check:
    def check(key: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise ConfigError(f"{key}: expected one of {', '.join(options)}, got {v!r}")
        return v

    return check


def text(key: str, v: Any) -> str:
    if not isinstance(v, str):
        raise ConfigError(f"{key}: expected a string, got {type(v).__name__} {v!r}")
    return v


def vector(n: int | None, lo: float | None = None) -> Check:
    def check(key: str, v: Any) -> list[float]:
        if not isinstance(v, list) or not all(_is_num(x) for x in v):
            raise ConfigError(f"{key}: expected a list of finite numbers, got {v!r}")
        if n is not None and len(v) != n:
            raise ConfigError(f"{key}: expected {n} numbers, got {len(v)}")
        if lo is not None and any(x < lo for x in v):
            raise ConfigError(f"{key}: every entry must be >= {lo}")
        return [float(x) for x in v]

    return check


def table(spec: dict[str, tuple[Check, Any]]) -> Check:
    """A sub-table validated against `spec` = {key: (check, default)}; defaults filled in."""

    def check(key: str, v: Any) -> dict[str, Any]:
        if not isinstance(v, dict):
            raise ConfigError(f"{key}: expected a table, got {type(v).__name__}")
        return _validate_table(key, v, spec)

    return check


REQUIRED = object()


def _validate_table(prefix: str, given: dict[str, Any], spec: dict[str, tuple[Check, Any]]) -> dict[str, Any]:
    unknown = sorted(set(given) - set(spec))
    if unknown:
        raise ConfigError(f"{prefix or 'top level'}: unknown key '{unknown[0]}' (allowed: {', '.join(sorted(spec))})")
    out: dict[str, Any] = {}
    for key, (check, default) in spec.items():
        name = f"{prefix}.{key}" if prefix else key
        if key in given:
            out[key] = check(name, given[key])
        elif default is REQUIRED:
            raise ConfigError(f"{name}: required key is missing")
        elif isinstance(default, dict):
            out[key] = check(name, copy.deepcopy(default))
        else:
            out[key] = copy.deepcopy(default)
    return out


# ----------------------------------------------------------------------------- schema
SINE_DISTURBANCE = {"amplitude": (number(0.0), 0.0), "omega": (number(), 0.0), "phase": (number(), 0.0)}


def _reference(key: str, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ConfigError(f"{key}: expected a table, got {type(v).__name__}")
    kind = choice("sine", "circle")(f"{key}.kind", v.get("kind", "sine"))
    if kind == "sine":
        spec = {
            "kind": (text, "sine"),
            "speed_mps": (number(0.0, open_lo=True), 5.0),
            "amplitude_m": (number(0.0), 1.0),
            "time_constant_s": (number(0.0, open_lo=True), 18.0),
        }
    else:
        spec = {
            "kind": (text, "circle"),
            "radius_m": (number(0.0, open_lo=True), 20.0),
            "speed_mps": (number(0.0, open_lo=True), 2.0),
        }
    return _validate_table(key, v, spec)


def _attack_rules(key: str, v: Any) -> list[dict[str, Any]]:
    if not isinstance(v, list) or not all(isinstance(r, dict) for r in v):
        raise ConfigError(f"{key}: expected an array of tables ([[attack.rules]])")
    # Imported here: the attacker's schedule code validates the rule bodies.
    from rrmpc.attacker.schedules import schedule_from_dict

    rules = []
    for n, rule in enumerate(v, start=1):
        rule = dict(rule)
        edges = rule.pop("edges", None)
        if not isinstance(edges, list) or not edges or not all(isinstance(e, str) for e in edges):
            raise ConfigError(f"attack rule {n}: 'edges' must be a non-empty list of strings")
        try:
            schedule_from_dict(rule)
        except ScheduleError as exc:
            raise ConfigError(f"attack rule {n}: {exc}") from None
        rules.append({"edges": list(edges), **rule})
    return rules


MPC_SPEC: dict[str, tuple[Check, Any]] = {
    "horizon_steps": (integer(1, 100), 8),
    "q_diag": (vector(6, 0.0), [20.0, 8.0, 1.0, 1.0, 1.0, 1.0]),
    "r_diag": (vector(3, 0.0), [0.01, 0.01, 0.01]),
    "p_diag": (vector(6, 0.0), [0.5] * 6),
    "epsilon": (number(0.0, open_lo=True), 0.01),
    "xi": (number(0.0, 1.0, open_lo=True), 0.8),
    "zeta": (number(0.0, 1.0), 0.25),
    "c_e": (number(0.0, open_lo=True), 0.5),
}

AUV_SPEC: dict[str, tuple[Check, Any]] = {
    "initial_state": (vector(6), [-0.1, 0.1, 0.0349, 5.0, 0.9848, 0.0]),
    "reference": (_reference, {"kind": "sine"}),
    "formulation": (choice(*FORMULATIONS), "force"),
    "sample_period_s": (number(0.0, open_lo=True), 0.1),
    "plant_substeps": (integer(1, 1000), 20),
    "buffer_exhausted": (choice("hold-last", "zero"), "hold-last"),
    "disturbance": (
        table(
            {
                "x": (table(SINE_DISTURBANCE), {"amplitude": 1.0 / 800.0, "omega": 1.0 / 20.0, "phase": math.pi / 4}),
                "y": (table(SINE_DISTURBANCE), {"amplitude": 1.0 / 1000.0, "omega": 1.0 / 25.0, "phase": math.pi / 2}),
            }
        ),
        {},
    ),
    "mpc": (table(MPC_SPEC), {}),
}

def _auto_or(check: Check) -> Check:
    """The string "auto" (computed by the design step) or a value accepted by `check`."""

    def inner(key: str, v: Any) -> Any:
        return "auto" if v == "auto" else check(key, v)

    return inner


def _neighbors(key: str, v: Any) -> list[int]:
    if not isinstance(v, list) or not all(_is_int(j) for j in v):
        raise ConfigError(f"{key}: expected a list of agent ids (integers), got {v!r}")
    if len(set(v)) != len(v):
        raise ConfigError(f"{key}: an agent is listed twice in {v}")
    return list(v)


VEHICLE_SPEC: dict[str, tuple[Check, Any]] = {
    "mass_kg": (number(0.0, open_lo=True), REQUIRED),
    "drag_coeff": (number(0.0), REQUIRED),
    "tire_radius_m": (number(0.0, open_lo=True), REQUIRED),
    "torque_limit_nm": (number(0.0, open_lo=True), REQUIRED),
    "initial_state": (vector(2), REQUIRED),
    "neighbors": (_neighbors, None),
    "disturbance": (table(SINE_DISTURBANCE), {}),
}


def _vehicles(key: str, v: Any) -> list[dict[str, Any]]:
    if not isinstance(v, list) or not v or not all(isinstance(t, dict) for t in v):
        raise ConfigError(f"{key}: expected a non-empty array of tables ([[fleet.vehicles]])")
    if len(v) > 64:
        raise ConfigError(f"{key}: at most 64 vehicles, got {len(v)}")
    return [_validate_table(f"{key}[{n}]", t, VEHICLE_SPEC) for n, t in enumerate(v, start=1)]


FLEET_SPEC: dict[str, tuple[Check, Any]] = {
    "vehicles": (_vehicles, REQUIRED),
    "topology": (choice(*TOPOLOGIES), "explicit"),
    "topology_seed": (integer(0), 0),
    "random_edge_probability": (number(0.0, 1.0), 0.3),
    "coupling_weight": (number(0.0), 0.022),
    "sample_period_s": (number(0.0, open_lo=True), 0.3),
    "horizon_steps": (integer(1, 100), 10),
    "q_diag": (vector(2, 0.0), [1.1, 1.1]),
    "r": (number(0.0), 1.0),
    "zeta": (number(0.0, 1.0), 0.25),
    "xi": (number(0.0, 1.0, open_lo=True), 0.91),
    "epsilon": (_auto_or(number(0.0, open_lo=True)), 0.70),
    "gain_k": (_auto_or(vector(2)), "auto"),
    "n_a": (_auto_or(integer(0, 1000)), "auto"),
    "position_limit_m": (number(0.0, open_lo=True), 1.5),
    "velocity_limit_mps": (number(0.0, open_lo=True), 1.5),
}

SYSTEM_SECTIONS = {"auv": "auv", "fleet": "fleet"}

TOP_SPEC: dict[str, tuple[Check, Any]] = {
    "scenario": (
        table(
            {
                "name": (text, "custom"),
                "description": (text, ""),
                "system": (choice(*SYSTEMS), REQUIRED),
                "steps": (integer(1, 10_000_000), 600),
                "seed": (integer(0, 2**63 - 1), 1),
                "clock": (choice(*CLOCKS), "lockstep"),
                "method": (text, "proposed"),
            }
        ),
        REQUIRED,
    ),
    "auv": (table(AUV_SPEC), {}),
    "fleet": (table(FLEET_SPEC), {}),
    "attack": (table({"rules": (_attack_rules, [])}), {}),
    "realtime": (
        table(
            {
                "deadline_fraction": (number(0.05, 1.0), 0.9),
                "startup_timeout_s": (number(1.0), 60.0),
            }
        ),
        {},
    ),
}


# ----------------------------------------------------------------------------- model
@dataclass(frozen=True)
class Scenario:
    """A validated, fully resolved scenario. `data` is the resolved TOML tree."""

    data: dict[str, Any]

    @property
    def name(self) -> str:
        return self.data["scenario"]["name"]

    @property
    def system(self) -> str:
        return self.data["scenario"]["system"]

    @property
    def steps(self) -> int:
        return self.data["scenario"]["steps"]

    @property
    def seed(self) -> int:
        return self.data["scenario"]["seed"]

    @property
    def clock(self) -> str:
        return self.data["scenario"]["clock"]

    @property
    def method(self) -> str:
        return self.data["scenario"]["method"]

    @property
    def attack_rules(self) -> list[dict[str, Any]]:
        return self.data["attack"]["rules"]

    @property
    def auv(self) -> dict[str, Any]:
        return self.data["auv"]

    def with_overrides(self, **overrides: Any) -> "Scenario":
        """A copy with [scenario] keys replaced (CLI --method/--seed/--steps/--clock), re-validated."""
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            if value is not None:
                data["scenario"][key] = value
        return scenario_from_dict(data, source=f"{self.name} with overrides")

    def to_toml(self) -> str:
        return dump_toml(self.data)


def scenario_from_dict(raw: dict[str, Any], source: str = "<dict>") -> Scenario:
    if not isinstance(raw.get("scenario"), dict):
        raise ConfigError(f"{source}: [scenario] table is missing")
    system = choice(*SYSTEMS)("scenario.system", raw["scenario"].get("system", None))
    other = "fleet" if system == "auv" else "auv"
    if other in raw:
        raise ConfigError(f"[{other}] given but scenario.system is '{system}'")
    spec = {k: v for k, v in TOP_SPEC.items() if k != other}
    data = _validate_table("", raw, spec)
    method = data["scenario"]["method"]
    methods = AUV_METHODS if system == "auv" else FLEET_METHODS
    if method not in methods:
        raise ConfigError(f"scenario.method: expected one of {', '.join(methods)} for system '{system}', got {method!r}")
    if system == "fleet":
        _resolve_topology(data)
    from rrmpc.attacker.build import edges_of
    from rrmpc.attacker.core import expand_selector

    for n, rule in enumerate(data["attack"]["rules"], start=1):
        for sel in rule["edges"]:
            try:
                expand_selector(sel, edges_of(data))
            except ScheduleError as exc:
                raise ConfigError(f"attack rule {n}: {exc}") from None
    return Scenario(data)


def _resolve_topology(data: dict[str, Any]) -> None:
    """Fill every vehicle's `neighbors` (N_i) from [fleet].topology and check them."""
    fleet = data["fleet"]
    vehicles = fleet["vehicles"]
    m = len(vehicles)
    kind = fleet["topology"]
    if kind == "explicit":
        for i, veh in enumerate(vehicles, start=1):
            if veh["neighbors"] is None:
                raise ConfigError(f"fleet.vehicles[{i}].neighbors: required when fleet.topology = 'explicit'")
    else:
        given = [i for i, veh in enumerate(vehicles, start=1) if veh["neighbors"] is not None]
        if given:
            raise ConfigError(f"fleet.vehicles[{given[0]}].neighbors: not allowed with fleet.topology = '{kind}'")
        for i, nbrs in enumerate(generate_topology(kind, m, fleet["random_edge_probability"], fleet["topology_seed"]),
                                 start=1):
            vehicles[i - 1]["neighbors"] = nbrs
        fleet["topology"] = "explicit"  # the resolved file lists the generated graph
    for i, veh in enumerate(vehicles, start=1):
        for j in veh["neighbors"]:
            if not 1 <= j <= m or j == i:
                raise ConfigError(f"fleet.vehicles[{i}].neighbors: {j} is not another agent (1..{m})")


def generate_topology(kind: str, m: int, p: float = 0.3, seed: int = 0) -> list[list[int]]:
    """Neighbour sets N_i (agents i listens to), 1-based, of a generated directed graph.

    line:   N_1 = {}, N_i = {i-1}              (a chain led by agent 1)
    ring:   N_i = {i-1}, N_1 = {m}             (a directed cycle)
    random: each ordered pair j -> i with probability p (seeded); an agent left without
            a neighbour listens to its ring predecessor, so every agent cooperates.
    """
    if m == 1:
        return [[]]
    if kind == "line":
        return [[]] + [[i - 1] for i in range(2, m + 1)]
    if kind == "ring":
        return [[m]] + [[i - 1] for i in range(2, m + 1)]
    if kind == "random":
        import numpy as np

        rng = np.random.default_rng(seed)
        out = []
        for i in range(1, m + 1):
            nbrs = [j for j in range(1, m + 1) if j != i and rng.random() < p]
            out.append(nbrs or [m if i == 1 else i - 1])
        return out
    raise ConfigError(f"unknown topology {kind!r}")


def builtin_names() -> list[str]:
    files = resources.files("rrmpc.orchestrator.scenarios")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in name (see `rrmpc scenarios`) or a path to a TOML file."""
    path = Path(name_or_path)
    if name_or_path in builtin_names():
        text_ = resources.files("rrmpc.orchestrator.scenarios").joinpath(f"{name_or_path}.toml").read_text()
        source = f"built-in scenario '{name_or_path}'"
    elif path.suffix == ".toml" or path.exists() or "/" in name_or_path:
        if not path.is_file():
            raise ConfigError(f"scenario file not found: {name_or_path}")
        try:
            text_ = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read scenario file {name_or_path}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"scenario file {name_or_path} is not UTF-8 text (byte {exc.start})") from None
        source = str(path)
    else:
        raise ConfigError(f"unknown scenario '{name_or_path}' (built-ins: {', '.join(builtin_names())}; or give a .toml path)")
    return scenario_from_text(text_, source)


def scenario_from_text(text_: str, source: str) -> Scenario:
    try:
        raw = tomllib.loads(text_)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None
    return scenario_from_dict(raw, source)




# ----------------------------------------------------------------------------- TOML dump
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: dict[str, Any]) -> str:
    """Write the resolved tree: top-level tables, inline sub-tables, arrays of tables."""
    lines: list[str] = []
    for section, body in data.items():
        scalars = {k: v for k, v in body.items() if not (isinstance(v, list) and v and isinstance(v[0], dict))}
        arrays = {k: v for k, v in body.items() if k not in scalars}
        if scalars or not arrays:
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
            lines.append("")
        for key, items in arrays.items():
            for item in items:
                lines.append(f"[[{section}.{key}]]")
                lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
                lines.append("")
    return "\n".join(lines)
