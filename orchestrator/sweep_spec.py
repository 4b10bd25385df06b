"""Sweep specs: key paths, grids and seeded samples over any scenario key, resolved points.

This is the pure part of `rrmpc sweep` (no execution, no files but the spec and its base
scenario): a sweep spec (TOML) names a base scenario, the keys to vary, the methods and the
seeds, and `expand` turns it into the list of `Point`s, each a fully resolved and validated
scenario tree with a content hash. The executor (`rrmpc.orchestrator.sweep`) runs them.

Key paths
---------
A key path names one key of a scenario document as TOML nests it: table names joined by
dots, and 1-based indices into arrays of tables (the numbering of vehicle ids and attack
rules in the scenario's own messages), or ``[*]`` for every element::

    scenario.steps
    fleet.coupling_weight
    auv.mpc.horizon_steps
    attack.rules[1].rate
    fleet.vehicles[2].initial_state
    fleet.vehicles[*].disturbance.amplitude

Every table on the way must exist in the resolved base scenario (defaults included); the
last key may be one the schema accepts but the base leaves out (e.g. ``attack.rules[1].stop``).
A point is the base document *as written* with its keys replaced (intermediate tables are
created), validated by the scenario schema like any scenario file; so an unknown key or a
bad value is refused with the schema's own one-line message.

Spec format
-----------
::

    [sweep]
    base = "auv-short-dos"              # built-in name, or a path relative to the spec file,
                                        # or a generated fleet: { generate = "fleet", agents = 8, topology = "ring" }
    name = "burst"                      # optional (default: the spec file's stem)
    methods = ["proposed", "standard"]  # optional (default: the base's method)
    seeds = [1, 2, 3]                   # or an integer n: seeds 1..n (default: the base's seed)

    [set]                               # optional: applied to every point
    "scenario.steps" = 200

    [grid]                              # the Cartesian product of every key's values
    "attack.rules[1].rate" = [0.03, 0.1]
    "attack.rules[1].alpha+attack.rules[1].gamma" = [[2.0, 0.3], [3.0, 0.4]]   # varied together

    [sample]                            # instead of [grid]: a seeded random sample
    size = 50
    seed = 7
    keys = { "fleet.coupling_weight" = { uniform = [0.0, 0.1] }, "fleet.horizon_steps" = { choice = [6, 10] } }

    [methods]                           # instead of sweep.methods: labelled compositions
    proposed = "proposed"               # a string sets scenario.method
    no-buffer = { "scenario.method" = "proposed", "auv.buffer_exhausted" = "zero" }

    [figures]                           # optional
    metrics = ["pos_rmse_m"]            # default: the system's headline metric
    ratio = ["proposed", "standard"]    # heat map numerator, denominator (default: first two methods)
    band = "min-max"                    # or "p10-p90", any percentiles

A generated base (the options of `rrmpc generate fleet`: ``agents``, ``topology``,
``coupling``, ``edge_probability``, ``alpha`` with ``gamma``, ``disturbance_amplitude``,
``steps``, ``seed``) makes those options keys too, under ``generate.``: ``generate.agents``,
``generate.topology``, ``generate.seed`` (the graph and the initial states; the scenario's
seed stays ``sweep.seeds``). A point's fleet is generated from them first, then its other
keys are applied.

Sample distributions: ``uniform = [lo, hi]``, ``log_uniform = [lo, hi]``, ``integers =
[lo, hi]`` (inclusive), ``choice = [v, ...]``; drawn with numpy's ``default_rng(seed)`` point
after point and key after key, so a larger ``size`` keeps the first points.

Points are enumerated grid point (first key slowest) x method x seed; a point's id is its
index in that order, and its hash (`point_key`) covers the resolved scenario tree only.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rrmpc.orchestrator.scenarios import builtin_names, load_document
from rrmpc.scenario import Scenario, scenario_from_dict
from rrmpc.wire.errors import ConfigError, SweepError

__all__ = ["Axis", "KeyPath", "Point", "SweepSpec", "apply_path", "expand", "load_spec", "parse_path", "point_key",
           "spec_from_text"]

#: Version of the resolved-point hash; changing what a point's result depends on bumps it.
KEY_FORMAT = 1

_SEGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_INDEX = re.compile(r"\[(\d+|\*)\]")
#: The one path of a method's preset name and of the seeds (set by `methods` and `seeds`).
METHOD_PATH, SEED_PATH = "scenario.method", "scenario.seed"
WILDCARD = "*"


# --------------------------------------------------------------------------- key paths
@dataclass(frozen=True)
class KeyPath:
    """A parsed key path.

    Attributes
    ----------
    text : str
        The path as written (the table's column name).
    parts : tuple
        Table keys (str) and 0-based list indices (int) or `WILDCARD`, in order.
    """

    text: str
    parts: tuple[str | int, ...]

    def __str__(self) -> str:
        return self.text


def parse_path(text: str) -> KeyPath:
    """Parse ``a.b[1].c`` into a `KeyPath` (indices 1-based in the text, 0-based in ``parts``).

    Parameters
    ----------
    text : str
        The key path.

    Returns
    -------
    KeyPath
        The parsed path.

    Raises
    ------
    SweepError
        If `text` is not a key path.
    """
    if not isinstance(text, str):
        raise SweepError(f"key path must be a string, got {text!r}")
    parts: list[str | int] = []
    pos = 0
    expect_segment = True
    while pos < len(text):
        if expect_segment:
            m = _SEGMENT.match(text, pos)
            if m is None:
                raise SweepError(f"'{text}' is not a key path (expected e.g. attack.rules[1].rate) at character {pos + 1}")
            parts.append(m.group())
            pos = m.end()
            expect_segment = False
            continue
        m = _INDEX.match(text, pos)
        if m is not None:
            if m.group(1) == WILDCARD:
                parts.append(WILDCARD)
            else:
                i = int(m.group(1))
                if i < 1:
                    raise SweepError(f"'{text}': indices are 1-based (vehicle ids, attack rule numbers): the first "
                                     f"element is [1]")
                parts.append(i - 1)
            pos = m.end()
        elif text[pos] == "." and pos + 1 < len(text):
            pos += 1
            expect_segment = True
        else:
            raise SweepError(f"'{text}' is not a key path (expected e.g. attack.rules[1].rate) at character {pos + 1}")
    if not parts:
        raise SweepError("empty key path")
    return KeyPath(text, tuple(parts))


def _where(parts: Sequence[str | int]) -> str:
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p + 1}]"
        elif p == WILDCARD:
            out += "[*]"
        else:
            out += f".{p}" if out else p
    return out or "top level"


def check_path(resolved: dict[str, Any], path: KeyPath) -> None:
    """Check that `path` names a key of the resolved tree (its last key may be absent).

    Parameters
    ----------
    resolved : dict
        The resolved scenario tree (``Scenario.data``).
    path : KeyPath
        The path.

    Raises
    ------
    SweepError
        One line naming the first part of the path the tree does not have.
    """
    nodes: list[Any] = [resolved]
    for n, part in enumerate(path.parts):
        last = n == len(path.parts) - 1
        nxt: list[Any] = []
        for node in nodes:
            if isinstance(part, str) and part != WILDCARD:
                if not isinstance(node, dict):
                    raise SweepError(f"'{path}': {_where(path.parts[:n])} is not a table (it holds {_kind(node)})")
                if part not in node:
                    if last:
                        continue  # an optional key the base leaves out: the schema decides
                    keys = ", ".join(sorted(node))
                    if n == 0:
                        raise SweepError(f"'{path}': the base scenario has no [{part}] table (it has: {keys})")
                    raise SweepError(f"'{path}': {_where(path.parts[:n])} has no key '{part}' (it has: {keys})")
                nxt.append(node[part])
            else:
                if not isinstance(node, list):
                    raise SweepError(f"'{path}': {_where(path.parts[:n])} is not an array (it holds {_kind(node)})")
                if part == WILDCARD:
                    if not node:
                        raise SweepError(f"'{path}': {_where(path.parts[:n])} is empty, [*] selects nothing")
                    nxt.extend(node)
                else:
                    assert isinstance(part, int)
                    if part >= len(node):
                        raise SweepError(f"'{path}': {_where(path.parts[:n])} has {len(node)} element(s), "
                                         f"no [{part + 1}]")
                    nxt.append(node[part])
        nodes = nxt


def _kind(v: Any) -> str:
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return f"the value {v!r}"


def apply_path(doc: dict[str, Any], path: KeyPath, value: Any) -> None:
    """Set the key `path` of the document `doc` to a copy of `value`, in place.

    Tables missing on the way are created (the schema fills their defaults in); arrays must
    exist in `doc`.

    Parameters
    ----------
    doc : dict
        A scenario document (as written or resolved).
    path : KeyPath
        The key (checked against the resolved tree by `check_path` first).
    value : object
        The new value.

    Raises
    ------
    SweepError
        If an array the path indexes is missing from `doc` or too short.
    """
    nodes: list[Any] = [doc]
    for n, part in enumerate(path.parts):
        last = n == len(path.parts) - 1
        nxt: list[Any] = []
        for node in nodes:
            if isinstance(part, str) and part != WILDCARD:
                if not isinstance(node, dict):
                    raise SweepError(f"'{path}': {_where(path.parts[:n])} is not a table in the base document")
                if last:
                    node[part] = copy.deepcopy(value)
                    continue
                if part not in node:
                    node[part] = [] if isinstance(path.parts[n + 1], int) or path.parts[n + 1] == WILDCARD else {}
                nxt.append(node[part])
            else:
                if not isinstance(node, list):
                    raise SweepError(f"'{path}': {_where(path.parts[:n])} is not an array in the base document")
                targets = range(len(node)) if part == WILDCARD else [part]
                for i in targets:
                    assert isinstance(i, int)
                    if i >= len(node):
                        raise SweepError(f"'{path}': {_where(path.parts[:n])} has {len(node)} element(s) in the base "
                                         f"document, no [{i + 1}]")
                    if last:
                        node[i] = copy.deepcopy(value)
                    else:
                        nxt.append(node[i])
        nodes = nxt


# --------------------------------------------------------------------------- spec
@dataclass(frozen=True)
class Axis:
    """One swept dimension: one key, or several keys varied together.

    Attributes
    ----------
    paths : tuple of KeyPath
        The keys (one, or several joined by ``+`` in the spec).
    values : tuple of tuple
        Grid: every value, each a tuple with one entry per path. Sample: empty.
    distribution : tuple or None
        Sample: ``(kind, argument)``, e.g. ``("uniform", (0.0, 1.0))``.
    """

    paths: tuple[KeyPath, ...]
    values: tuple[tuple[Any, ...], ...] = ()
    distribution: tuple[str, Any] | None = None

    @property
    def label(self) -> str:
        """The axis name: its key, or its keys joined by ``+``."""
        return "+".join(p.text for p in self.paths)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring for the TOML format).

    Attributes
    ----------
    name : str
        The sweep's name (figure titles, default output directory).
    source : str
        Where the spec came from (messages).
    base_ref : str
        The base scenario as named in the spec.
    base : Scenario
        The base scenario, validated.
    base_doc : dict
        The base scenario document as written.
    methods : tuple of (str, tuple of (KeyPath, object))
        Each method's label and the keys it sets.
    seeds : tuple of int
        The seeds (``scenario.seed``).
    fixed : tuple of (KeyPath, object)
        The keys ``[set]`` applies to every point.
    mode : str
        ``"grid"``, ``"sample"`` or ``"none"`` (methods x seeds only).
    axes : tuple of Axis
        The swept dimensions.
    sample_size, sample_seed : int
        The random sample's size and seed (mode ``"sample"``).
    metrics : tuple of str
        The metrics the figures plot (empty: the system's headline).
    ratio : tuple of str
        The heat map's numerator and denominator methods (empty: the first two).
    band : tuple of float
        The seed band's percentiles (0, 100 for min-max).
    text : str
        The spec file's text.
    generator : dict or None
        The options of a generated base (`rrmpc.orchestrator.generate.fleet_scenario`).
    """

    name: str
    source: str
    base_ref: str
    base: Scenario
    base_doc: dict[str, Any]
    methods: tuple[tuple[str, tuple[tuple[KeyPath, Any], ...]], ...]
    seeds: tuple[int, ...]
    fixed: tuple[tuple[KeyPath, Any], ...]
    mode: str
    axes: tuple[Axis, ...]
    sample_size: int = 0
    sample_seed: int = 0
    metrics: tuple[str, ...] = ()
    ratio: tuple[str, ...] = ()
    band: tuple[float, float] = (0.0, 100.0)
    text: str = field(default="", repr=False)
    generator: dict[str, Any] | None = None

    @property
    def keys(self) -> tuple[KeyPath, ...]:
        """Every swept key, axis after axis."""
        return tuple(p for a in self.axes for p in a.paths)

    @property
    def method_labels(self) -> tuple[str, ...]:
        """The methods' labels, in spec order."""
        return tuple(m for m, _ in self.methods)

    def size(self) -> int:
        """The number of points (closed loops) of the sweep.

        Returns
        -------
        int
            Sweep points x methods x seeds.
        """
        n = self.sample_size if self.mode == "sample" else math.prod(len(a.values) for a in self.axes)
        return n * len(self.methods) * len(self.seeds)


_TABLES = {"sweep": ("base", "name", "methods", "seeds", "description"), "set": None, "grid": None,
           "sample": ("size", "seed", "keys"), "methods": None, "figures": ("metrics", "ratio", "band")}
_DISTRIBUTIONS = ("uniform", "log_uniform", "integers", "choice")


def load_spec(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep spec file.

    Parameters
    ----------
    path : str or path-like
        The TOML file.

    Returns
    -------
    SweepSpec
        The validated spec.

    Raises
    ------
    SweepError
        One line naming the problem (missing file, bad TOML, unknown key, bad value).
    """
    p = Path(path)
    if not p.is_file():
        raise SweepError(f"sweep spec not found: {os.fspath(path)}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"cannot read sweep spec {os.fspath(path)}: {exc}") from None
    return spec_from_text(text, str(p), base_dir=p.parent, default_name=p.stem)


def spec_from_text(text: str, source: str = "<spec>", base_dir: str | os.PathLike[str] = ".",
                   default_name: str = "sweep") -> SweepSpec:
    """Validate the TOML text of a sweep spec.

    Parameters
    ----------
    text : str
        The spec.
    source : str
        Where it came from (the prefix of every message).
    base_dir : str or path-like
        The directory a relative ``sweep.base`` path is taken from.
    default_name : str
        The sweep's name when ``sweep.name`` is not given.

    Returns
    -------
    SweepSpec
        The validated spec; every key path is checked against the base scenario and every
        grid value validated by the scenario schema.

    Raises
    ------
    SweepError
        One line, prefixed with `source`.
    """
    try:
        return _spec(text, source, Path(base_dir), default_name)
    except SweepError as exc:
        raise SweepError(f"{source}: {exc}") from None


def _spec(text: str, source: str, base_dir: Path, default_name: str) -> SweepSpec:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"invalid TOML: {exc}") from None
    for table, allowed in _TABLES.items():
        if table in raw and not isinstance(raw[table], dict):
            raise SweepError(f"{table}: expected a table")
        if allowed is not None and table in raw:
            bad = sorted(set(raw[table]) - set(allowed))
            if bad:
                raise SweepError(f"{table}: unknown key '{bad[0]}' (allowed: {', '.join(allowed)})")
    unknown = sorted(set(raw) - set(_TABLES))
    if unknown:
        raise SweepError(f"unknown table '{unknown[0]}' (allowed: {', '.join(_TABLES)})")
    sw = raw.get("sweep")
    if not isinstance(sw, dict) or "base" not in sw:
        raise SweepError("sweep.base is missing: name the base scenario ([sweep] base = \"auv-nominal\")")
    base_ref = sw["base"]
    generator: dict[str, Any] | None = None
    if isinstance(base_ref, dict):
        generator = _generator_options(base_ref)
        base = _generated(generator, "sweep.base")
        doc = base.data
        base_ref = "generated " + ", ".join(f"{k}={v}" for k, v in base_ref.items())
    elif not isinstance(base_ref, str) or not base_ref:
        raise SweepError(f"sweep.base: expected a scenario name or path, or {{ generate = \"fleet\", ... }}, got "
                         f"{base_ref!r}")
    else:
        ref = base_ref if base_ref in builtin_names() or Path(base_ref).is_absolute() else str(base_dir / base_ref)
        if base_ref not in builtin_names() and not Path(ref).is_file():
            raise SweepError(f"sweep.base: '{base_ref}' is neither a built-in scenario ({', '.join(builtin_names())}) "
                             f"nor a file")
        try:
            doc, base = load_document(ref)
        except ConfigError as exc:
            raise SweepError(f"sweep.base: {exc}") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise SweepError(f"sweep.base: cannot read {base_ref}: {exc}") from None
    name = sw.get("name", default_name)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name):
        raise SweepError(f"sweep.name: expected letters, digits, '.', '_' or '-', got {name!r}")
    if not isinstance(sw.get("description", ""), str):
        raise SweepError("sweep.description: expected a string")
    resolved = base.data if generator is None else {**base.data, GENERATE: generator}

    def key_value(k: str, v: Any) -> tuple[KeyPath, Any]:
        path = parse_path(k)
        check_path(resolved, path)
        return path, v

    # fixed keys
    fixed = tuple(key_value(k, v) for k, v in raw.get("set", {}).items())
    # methods
    if "methods" in sw and "methods" in raw:
        raise SweepError("give the methods either as sweep.methods or as a [methods] table, not both")
    methods: list[tuple[str, tuple[tuple[KeyPath, Any], ...]]] = []
    if "methods" in raw:
        if not raw["methods"]:
            raise SweepError("[methods] is empty")
        for label, comp in raw["methods"].items():
            if isinstance(comp, str):
                methods.append((label, ((parse_path(METHOD_PATH), comp),)))
            elif isinstance(comp, dict) and comp:
                methods.append((label, tuple(key_value(k, v) for k, v in comp.items())))
            else:
                raise SweepError(f"methods.{label}: expected a method name or a table of key paths, got {comp!r}")
    else:
        names = sw.get("methods", [base.method])
        if not isinstance(names, list) or not names or not all(isinstance(x, str) and x for x in names):
            raise SweepError(f"sweep.methods: expected a non-empty list of method names, got {names!r}")
        if len(set(names)) != len(names):
            raise SweepError(f"sweep.methods: a method is listed twice: {names}")
        methods = [(m, ((parse_path(METHOD_PATH), m),)) for m in names]
    for label, _ in methods:
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._+-]*", label):
            raise SweepError(f"method label {label!r}: use letters, digits, '.', '_', '+' or '-'")
    # seeds
    seeds_raw = sw.get("seeds", [base.seed])
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise SweepError(f"sweep.seeds: an integer count must be >= 1, got {seeds_raw}")
        seeds = tuple(range(1, seeds_raw + 1))
    elif isinstance(seeds_raw, list) and seeds_raw and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                           for s in seeds_raw):
        if len(set(seeds_raw)) != len(seeds_raw):
            raise SweepError(f"sweep.seeds: a seed is listed twice: {seeds_raw}")
        seeds = tuple(seeds_raw)
    else:
        raise SweepError(f"sweep.seeds: expected a count >= 1 or a non-empty list of integers >= 0, got {seeds_raw!r}")
    # axes
    if "grid" in raw and "sample" in raw:
        raise SweepError("give [grid] or [sample], not both")
    axes: list[Axis] = []
    mode, size, sseed = "none", 0, 0
    if "grid" in raw:
        mode = "grid"
        if not raw["grid"]:
            raise SweepError("[grid] is empty")
        for k, vals in raw["grid"].items():
            paths = tuple(parse_path(t) for t in k.split("+"))
            for p in paths:
                check_path(resolved, p)
            if not isinstance(vals, list) or not vals:
                raise SweepError(f"grid '{k}': expected a non-empty array of values, got {vals!r}")
            tuples = []
            for v in vals:
                if len(paths) == 1:
                    tuples.append((v,))
                elif isinstance(v, list) and len(v) == len(paths):
                    tuples.append(tuple(v))
                else:
                    raise SweepError(f"grid '{k}': each value must be an array of {len(paths)} values (one per key), "
                                     f"got {v!r}")
            canon = [json.dumps(t, sort_keys=True) for t in tuples]
            if len(set(canon)) != len(canon):
                raise SweepError(f"grid '{k}': a value is listed twice")
            axes.append(Axis(paths, tuple(tuples)))
    elif "sample" in raw:
        mode = "sample"
        s = raw["sample"]
        size, sseed = s.get("size"), s.get("seed", 0)
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise SweepError(f"sample.size: expected an integer >= 1, got {size!r}")
        if not isinstance(sseed, int) or isinstance(sseed, bool) or sseed < 0:
            raise SweepError(f"sample.seed: expected an integer >= 0, got {sseed!r}")
        keys = s.get("keys")
        if not isinstance(keys, dict) or not keys:
            raise SweepError("sample.keys: expected a table of key paths, e.g. { \"fleet.coupling_weight\" = "
                             "{ uniform = [0.0, 0.1] } }")
        for k, dist in keys.items():
            path = parse_path(k)
            check_path(resolved, path)
            axes.append(Axis((path,), (), _distribution(k, dist)))
    # conflicts: one key set in one place
    owners: dict[str, str] = {}
    groups: list[tuple[str, list[KeyPath]]] = [("[set]", [p for p, _ in fixed]),
                                               (f"[{mode}]", [p for a in axes for p in a.paths])]
    groups += [(f"method {m}", [p for p, _ in comp]) for m, comp in methods]
    for where, owned in groups:
        if len({p.text for p in owned}) != len(owned):
            raise SweepError(f"{where}: a key is given twice")
        for p in owned:
            if p.text == SEED_PATH:
                raise SweepError(f"{where} sets {SEED_PATH}: give the seeds as sweep.seeds")
            if p.text == METHOD_PATH and not where.startswith("method"):
                raise SweepError(f"{where} sets {METHOD_PATH}: give the methods as sweep.methods or [methods]")
            if p.text in owners and not (where.startswith("method") and owners[p.text].startswith("method")):
                raise SweepError(f"'{p}' is set by both {owners[p.text]} and {where}")
            owners.setdefault(p.text, where)
    # figures
    fig = raw.get("figures", {})
    metrics = fig.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) and m for m in metrics):
        raise SweepError(f"figures.metrics: expected a list of metric names, got {metrics!r}")
    ratio = fig.get("ratio", [])
    labels = [m for m, _ in methods]
    if not isinstance(ratio, list) or (ratio and (len(ratio) != 2 or ratio[0] == ratio[1]
                                                  or not all(r in labels for r in ratio))):
        raise SweepError(f"figures.ratio: expected two different methods of the sweep ({', '.join(labels)}), "
                         f"got {ratio!r}")
    band = _band(fig.get("band", "min-max"))
    spec = SweepSpec(name=name, source=source, base_ref=base_ref, base=base, base_doc=doc, methods=tuple(methods),
                     seeds=seeds, fixed=fixed, mode=mode, axes=tuple(axes), sample_size=size, sample_seed=sseed,
                     metrics=tuple(metrics), ratio=tuple(ratio), band=band, text=text, generator=generator)
    _check_values(spec)
    return spec


#: The pseudo-table of a generated base's options, and the options with their defaults.
GENERATE = "generate"
_GENERATOR_DEFAULTS: dict[str, Any] = {"agents": 4, "topology": "ring", "coupling": 0.022, "edge_probability": 0.3,
                                       "alpha": None, "gamma": None, "disturbance_amplitude": 0.0015, "steps": 100,
                                       "seed": 1}


def _generator_options(table: dict[str, Any]) -> dict[str, Any]:
    if table.get(GENERATE) != "fleet":
        raise SweepError(f"sweep.base: a generated base needs generate = \"fleet\", got {table.get(GENERATE)!r}")
    opts = {k: v for k, v in table.items() if k != GENERATE}
    bad = sorted(set(opts) - set(_GENERATOR_DEFAULTS))
    if bad:
        raise SweepError(f"sweep.base: unknown generator option '{bad[0]}' (allowed: {', '.join(_GENERATOR_DEFAULTS)})")
    return {**_GENERATOR_DEFAULTS, **opts}


def _generated(opts: dict[str, Any], what: str) -> Scenario:
    """The fleet scenario `rrmpc generate fleet` makes of these options."""
    from rrmpc.orchestrator.generate import fleet_scenario

    bad = sorted(set(opts) - set(_GENERATOR_DEFAULTS))
    if bad:
        raise SweepError(f"{what}: '{GENERATE}.{bad[0]}' is not a generator option (allowed: "
                         f"{', '.join(_GENERATOR_DEFAULTS)})")
    for key in ("agents", "steps", "seed"):
        v = opts[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < (0 if key == "seed" else 1):
            raise SweepError(f"{what}: {GENERATE}.{key}: expected an integer >= {0 if key == 'seed' else 1}, got {v!r}")
    for key in ("coupling", "edge_probability", "disturbance_amplitude"):
        v = opts[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
                or (key == "edge_probability" and v > 1):
            upper = " and <= 1" if key == "edge_probability" else ""
            raise SweepError(f"{what}: {GENERATE}.{key}: expected a number >= 0{upper}, got {v!r}")
    if (opts["alpha"] is None) != (opts["gamma"] is None):
        raise SweepError(f"{what}: {GENERATE}.alpha and {GENERATE}.gamma go together")
    attack = None if opts["alpha"] is None else {"kind": "frequency-duration", "alpha": opts["alpha"],
                                                 "gamma": opts["gamma"]}
    try:
        return fleet_scenario(opts["agents"], opts["topology"], coupling_weight=float(opts["coupling"]),
                              steps=opts["steps"], seed=opts["seed"], edge_probability=float(opts["edge_probability"]),
                              attack=attack, disturbance_amplitude=float(opts["disturbance_amplitude"]))
    except (ConfigError, ValueError) as exc:
        raise SweepError(f"{what}: generated fleet: {exc}") from None


def _distribution(k: str, dist: Any) -> tuple[str, Any]:
    if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in _DISTRIBUTIONS:
        raise SweepError(f"sample.keys '{k}': expected one of {{ {' | '.join(f'{d} = ...' for d in _DISTRIBUTIONS)} }}, "
                         f"got {dist!r}")
    kind, arg = next(iter(dist.items()))
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise SweepError(f"sample.keys '{k}': choice needs a non-empty array of values")
        return kind, tuple(arg)
    ok = isinstance(arg, list) and len(arg) == 2
    if kind == "integers":
        ok = ok and all(isinstance(x, int) and not isinstance(x, bool) for x in arg) and arg[0] <= arg[1]
    else:
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in arg) \
            and arg[0] <= arg[1] and (kind != "log_uniform" or arg[0] > 0)
    if not ok:
        need = "integers lo <= hi" if kind == "integers" else "finite lo <= hi" + (", lo > 0" if kind == "log_uniform"
                                                                                     else "")
        raise SweepError(f"sample.keys '{k}': {kind} needs [lo, hi] with {need}, got {arg!r}")
    return kind, (arg[0], arg[1])


def _band(band: Any) -> tuple[float, float]:
    if band == "min-max":
        return (0.0, 100.0)
    m = re.fullmatch(r"p(\d{1,2}(?:\.\d+)?)-p(\d{1,3}(?:\.\d+)?)", band) if isinstance(band, str) else None
    if m is None or not 0 <= float(m.group(1)) < float(m.group(2)) <= 100:
        raise SweepError(f"figures.band: expected \"min-max\" or percentiles \"pLO-pHI\" (e.g. \"p10-p90\"), got "
                         f"{band!r}")
    return (float(m.group(1)), float(m.group(2)))


# --------------------------------------------------------------------------- points
@dataclass(frozen=True)
class Point:
    """One closed loop of a sweep.

    Attributes
    ----------
    index : int
        The point id (its place in the enumeration: grid point x method x seed).
    values : dict
        Swept key path -> value.
    method : str
        The method's label.
    seed : int
        ``scenario.seed``.
    data : dict
        The resolved, validated scenario tree.
    key : str
        `point_key` of `data`.
    """

    index: int
    values: dict[str, Any]
    method: str
    seed: int
    data: dict[str, Any]
    key: str


def point_key(kind: str, data: dict[str, Any], params: Any = None) -> str:
    """The content hash that keys a point's cached result.

    Parameters
    ----------
    kind : str
        What is computed from the scenario (the evaluator's name).
    data : dict
        The resolved scenario tree.
    params : object, optional
        Further JSON-able inputs of the evaluator.

    Returns
    -------
    str
        24 hex digits of the SHA-256 of the canonical JSON of the three (and `KEY_FORMAT`), without
        ``[solver].compile_missing``: compiled or not, a compiled path's iterates are the same.
    """
    if "compile_missing" in data.get("solver", {}):
        data = {**data, "solver": {k: v for k, v in data["solver"].items() if k != "compile_missing"}}
    blob = json.dumps({"format": KEY_FORMAT, "kind": kind, "scenario": data, "params": params}, sort_keys=True,
                      separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _sample_values(spec: SweepSpec) -> list[tuple[tuple[Any, ...], ...]]:
    import numpy as np

    rng = np.random.default_rng(spec.sample_seed)
    out = []
    for _ in range(spec.sample_size):
        row = []
        for axis in spec.axes:
            assert axis.distribution is not None
            kind, arg = axis.distribution
            if kind == "uniform":
                v: Any = float(rng.uniform(arg[0], arg[1]))
            elif kind == "log_uniform":
                v = float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
            elif kind == "integers":
                v = int(rng.integers(arg[0], arg[1], endpoint=True))
            else:
                v = copy.deepcopy(arg[int(rng.integers(0, len(arg)))])
            row.append((v,))
        out.append(tuple(row))
    return out


def _combinations(spec: SweepSpec) -> list[tuple[tuple[Any, ...], ...]]:
    if spec.mode == "grid":
        return list(itertools.product(*(a.values for a in spec.axes)))
    if spec.mode == "sample":
        return _sample_values(spec)
    return [()]


def _resolve(spec: SweepSpec, combo: Sequence[tuple[Any, ...]], method_keys: Sequence[tuple[KeyPath, Any]],
             seed: int | None, what: str) -> Scenario:
    edits = [*spec.fixed, *((p, v) for axis, vals in zip(spec.axes, combo) for p, v in zip(axis.paths, vals)),
             *method_keys]
    if spec.generator is not None:
        opts = {GENERATE: copy.deepcopy(spec.generator)}
        for path, v in edits:
            if path.parts[0] == GENERATE:
                apply_path(opts, path, v)
        doc = copy.deepcopy(_generated(opts[GENERATE], what).data)
        edits = [(p, v) for p, v in edits if p.parts[0] != GENERATE]
    else:
        doc = copy.deepcopy(spec.base_doc)
    for path, v in edits:
        apply_path(doc, path, v)
    if seed is not None:
        apply_path(doc, parse_path(SEED_PATH), seed)
    try:
        scn = scenario_from_dict(doc, source=what, systems={spec.base.system: spec.base.schema})
    except ConfigError as exc:
        raise SweepError(f"{what}: {exc}") from None
    if scn.clock != "lockstep":
        raise SweepError(f"{what}: sweeps close the loop in process, which runs only the lockstep clock "
                         f"(scenario.clock = {scn.clock!r})")
    return scn


def _check_values(spec: SweepSpec) -> None:
    """Every [set] key, grid value and method alone on the base: the schema's message names the bad one."""
    if spec.fixed:
        _resolve(spec, [], [], None, "[set]")
    for m, comp in spec.methods:
        _resolve(spec, [], comp, None, f"method {m}")
    for n, axis in enumerate(spec.axes):
        for vals in axis.values:
            combo = [a.values[0] if i != n else vals for i, a in enumerate(spec.axes)]
            shown = ", ".join(f"{json.dumps(v)}" for v in vals)
            _resolve(spec, combo, [], None, f"grid '{axis.label}' value {shown}")


def expand(spec: SweepSpec) -> list[Point]:
    """Every point of the sweep, resolved and validated, in point-id order.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.

    Returns
    -------
    list of Point
        Grid point (or sample point) x method x seed.

    Raises
    ------
    SweepError
        A point the scenario schema refuses, named by its values.
    """
    points: list[Point] = []
    for combo in _combinations(spec):
        values = {p.text: v for axis, vals in zip(spec.axes, combo) for p, v in zip(axis.paths, vals)}
        for label, comp in spec.methods:
            for seed in spec.seeds:
                shown = ", ".join(f"{k}={json.dumps(v)}" for k, v in values.items())
                what = f"point {len(points)} ({shown + ', ' if shown else ''}method {label}, seed {seed})"
                try:
                    scn = _resolve(spec, combo, comp, seed, what)
                except SweepError as exc:
                    raise SweepError(f"{spec.source}: {exc}") from None
                points.append(Point(len(points), dict(values), label, seed, scn.data, point_key("metrics", scn.data)))
    return points
