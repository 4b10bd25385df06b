"""Fuzzing every role's handlers: ``python -m rrmpc.orchestrator.fuzz --examples 100000``.

Each target is a role node built exactly as the in-process harness builds it (a
`RoleRuntime` on a memory bus, the node from the system's ``build_node``), or the
orchestrator's `Conductor`. Its handlers are called directly with inputs on every key it
subscribes to: random bytes, damaged msgpack, and structured-but-wrong packets derived
from a valid one by mutations (wrong shapes incl. zero rows, NaN/inf, huge ints, wrong
types, steps outside the window, unknown or missing fields, another run or edge). Every
mutation knows whether it makes the input *degenerate* (one a receiver must drop). A
finding is

* ``exception``: anything escaping a handler (a "error" status raising `RunError` in the
  conductor is the protocol, not a finding);
* ``accepted``: a degenerate input that changed the node's state (buffers, measurements,
  pending sequences, flags, the step book).

The decoders (`decode`, `decode_control`) are fuzzed alone as well: they may raise only
`PacketError`. The run is seeded (``--seed``) and reports the inputs tried and the
findings per target. ``tests/test_fuzz_roles.py`` runs the same targets with hypothesis.
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from rrmpc.orchestrator.conductor import Conductor
from rrmpc.orchestrator.harness import IN_PROCESS_RUN_ID
from rrmpc.orchestrator.system import system_of
from rrmpc.scenario import Scenario
from rrmpc.wire.bus import Handler, MemoryBus
from rrmpc.wire.errors import PacketError, RunError
from rrmpc.wire.keys import ROLE_PLANT, Keys, parse_neighbour_edge, parse_vehicle_edge
from rrmpc.wire.packets import decode, decode_control
from rrmpc.wire.runtime import RoleRuntime

#: The scenarios whose roles are fuzzed (every node class, both plant cores).
SCENARIOS = ("auv-nominal", "fleet-thesis")


class FuzzBus(MemoryBus):
    """A `MemoryBus` that records every subscription and keeps what handlers publish (never delivered)."""

    def __init__(self) -> None:
        super().__init__()
        self.subscriptions: list[tuple[str, Handler]] = []
        self.published: list[tuple[str, bytes]] = []

    def subscribe(self, key_expr: str, handler: Handler) -> None:
        super().subscribe(key_expr, handler)
        self.subscriptions.append((key_expr, handler))

    def publish(self, key: str, payload: bytes) -> None:
        self.published.append((key, payload))


@dataclass
class Channel:
    """One key a target listens on, the handler behind it, and a valid message for it.

    Attributes
    ----------
    key : str
        A concrete key matching the subscription.
    handler : callable
        ``handler(key, payload)``.
    kind : {"data", "control"}
        The codec of the key.
    template : callable
        A valid message for the key at the target's current state, as a msgpack map.
    expected : dict
        Data channels: array name -> accepted shape (None: any length >= 1).
    deliver_valid : bool
        Whether an unmutated (valid) message may be delivered (False for the clock: a valid
        tick would run a whole step).
    """

    key: str
    handler: Handler
    kind: str
    template: Callable[[], dict[str, Any]]
    expected: dict[str, tuple[int | None, ...]] = field(default_factory=dict)
    deliver_valid: bool = True


@dataclass
class Target:
    """A node (or the conductor) under fuzzing.

    Attributes
    ----------
    name : str
        E.g. ``auv/plant``.
    channels : list of Channel
        Every key it subscribes to.
    state : callable
        A comparable snapshot of the state a rejected input must leave unchanged.
    bus : FuzzBus
        Its bus (what it published).
    """

    name: str
    channels: list[Channel]
    state: Callable[[], Any]
    bus: FuzzBus


def freeze(obj: Any) -> Any:
    """A comparable, hashable copy of nested dicts/lists/sets/arrays (arrays by shape and bits)."""
    if isinstance(obj, np.ndarray):
        return ("ndarray", obj.shape, str(obj.dtype), obj.tobytes())
    if isinstance(obj, dict):
        return ("dict", tuple(sorted(((repr(k), freeze(v)) for k, v in obj.items()))))
    if isinstance(obj, (set, frozenset)):
        return ("set", tuple(sorted(repr(freeze(v)) for v in obj)))
    if isinstance(obj, (list, tuple)):
        return ("list", tuple(freeze(v) for v in obj))
    if isinstance(obj, float) and obj != obj:
        return ("nan",)
    return (type(obj).__name__, obj)


# ---------------------------------------------------------------------- targets
def _data_template(keys: Keys, sender: str, edge: str, arrays: Callable[[], dict[str, np.ndarray]],
                   k_window: Callable[[], tuple[int, int]], meta: dict[str, Any] | None = None
                   ) -> Callable[[], dict[str, Any]]:
    rng = random.Random(0)

    def make() -> dict[str, Any]:
        lo, hi = k_window()
        k = rng.randint(lo, hi)
        return {"v": 1, "run": keys.run_id, "from": sender, "edge": edge, "k": k, "t_gen": 0.1 * k,
                "arrays": {n: {"shape": list(a.shape), "data": np.asarray(a, "<f8").tobytes()}
                           for n, a in arrays().items()},
                "meta": dict(meta or {})}

    return make


def _control_template(keys: Keys, kind: str, body: Callable[[], dict[str, Any]]) -> Callable[[], dict[str, Any]]:
    return lambda: {"v": 1, "run": keys.run_id, "kind": kind, "body": body()}


def _rows(rng: random.Random, cols: int | None, rows: int | None = None) -> np.ndarray:
    n = rows if rows is not None else rng.randint(1, 12)
    shape = (n,) if cols is None else (n, cols)
    return np.array([rng.uniform(-1e4, 1e4) for _ in range(int(np.prod(shape)))]).reshape(shape)


def build_targets(scenarios: tuple[str, ...] = SCENARIOS) -> list[Target]:
    """Every role node of ``scenarios`` and the conductor of each, built as the harness builds them.

    Parameters
    ----------
    scenarios : tuple of str
        Built-in scenario names (or TOML paths).

    Returns
    -------
    list of Target
        One target per role and one per conductor.
    """
    from rrmpc.orchestrator.scenarios import load_scenario

    targets: list[Target] = []
    for name in scenarios:
        scn = load_scenario(name).with_overrides(steps=50)
        system = system_of(scn)
        layout = system.layout(scn)
        for role in layout.roles:
            bus = FuzzBus()
            rt = RoleRuntime(role, IN_PROCESS_RUN_ID, bus)
            rt.steps = scn.steps
            node = system.build_node(role, rt, scn)
            targets.append(_node_target(f"{scn.system}/{role}", scn, rt, node, bus, layout.roles))
        bus = FuzzBus()
        conductor = Conductor(Keys(IN_PROCESS_RUN_ID), bus, layout, system.sink(scn), scn.steps)
        targets.append(_conductor_target(f"{scn.system}/conductor", scn, conductor, bus))
    return targets


def _clock_channel(keys: Keys, key: str, handler: Handler) -> Channel:
    rng = random.Random(1)
    phase = "actuate" if key == keys.actuation_clock() else "sense"
    return Channel(key, handler, "control",
                   _control_template(keys, "tick", lambda: {"k": rng.randint(0, 3), "phase": phase,
                                                            "all_in_terminal": rng.random() < 0.5}),
                   deliver_valid=False)


def _node_target(name: str, scn: Scenario, rt: RoleRuntime, node: Any, bus: FuzzBus, roles: tuple[str, ...]
                 ) -> Target:
    from rrmpc.agents.node import AuvControllerNode, VehicleControllerNode
    from rrmpc.attacker.node import AttackerNode
    from rrmpc.plant.node import PlantNode

    keys, rng = rt.keys, random.Random(2)
    channels: list[Channel] = []
    for key_expr, handler in bus.subscriptions:
        if key_expr in keys.clocks():
            channels.append(_clock_channel(keys, key_expr, handler))
        elif isinstance(node, PlantNode):
            edge = keys.edge_from_rx_key(key_expr)
            sender = "controller/auv" if edge == "auv/ca" else f"controller/veh/{parse_vehicle_edge(edge)[0]}"  # type: ignore[index]
            cols = 3 if edge == "auv/ca" else None
            arr = "F" if edge == "auv/ca" else "T"
            channels.append(Channel(key_expr, handler, "data", _data_template(
                keys, sender, edge, lambda c=cols, a=arr: {a: _rows(rng, c)},  # type: ignore[misc]
                lambda: (node.actuated + 1, node.actuated + 2)), {arr: (None, 3) if cols else (None,)}))
        elif isinstance(node, (AuvControllerNode, VehicleControllerNode)) and key_expr == keys.rx(node.sensor.edge):
            n = 6 if isinstance(node, AuvControllerNode) else 2
            channels.append(Channel(key_expr, handler, "data", _data_template(
                keys, ROLE_PLANT, node.sensor.edge, lambda n=n: {"x": _rows(rng, None, n)},  # type: ignore[misc]
                lambda: (node.sensor.step_now, node.sensor.step_now + 1)), {"x": (n,)}))
        elif isinstance(node, VehicleControllerNode):
            edge = keys.edge_from_rx_key(key_expr)
            j = parse_neighbour_edge(edge)[0]  # type: ignore[index]
            channels.append(Channel(key_expr, handler, "data", _data_template(
                keys, f"controller/veh/{j}", edge, lambda: {"x": _rows(rng, 2, node.length)},
                lambda: (node.sensor.step_now, node.sensor.step_now + 1)), {"x": (node.length, 2)}))
        elif isinstance(node, AttackerNode):
            for edge in _edges(scn):
                sender = ROLE_PLANT if edge.endswith("/sc") else "controller/auv" if edge == "auv/ca" else \
                    f"controller/veh/{(parse_vehicle_edge(edge) or parse_neighbour_edge(edge))[0]}"  # type: ignore[index]
                channels.append(Channel(keys.tx(edge), handler, "data", _data_template(
                    keys, sender, edge, lambda: {"x": _rows(rng, None, 2)}, lambda: (0, 3))))
        else:
            raise AssertionError(f"{name}: no channel for subscription {key_expr}")

    def state() -> Any:
        snap: dict[str, Any] = {"finished": rt.finished}
        if isinstance(node, PlantNode):
            snap["actuated"] = node.actuated
            snap["buffers"] = {e: (b.sequence, b.t_s) for e, b in node.core.actuators.items()}
        if isinstance(node, (AuvControllerNode, VehicleControllerNode)):
            snap["measurements"] = (node.sensor.by_step, node.sensor.step_now)
        if isinstance(node, VehicleControllerNode):
            snap["pending"], snap["x_now"] = node.pending, node.x_now
            snap["fleet_in_terminal"] = node.fleet_in_terminal
        if isinstance(node, AttackerNode):
            record = node.core.record()  # grows with every accepted packet: its length and tail suffice
            snap["decisions"] = (len(record), record[-1:])
        return freeze(snap)

    return Target(name, channels, state, bus)


def _edges(scn: Scenario) -> list[str]:
    from rrmpc.scenario import edges_of

    return list(edges_of(scn.data)) if scn.system == "fleet" else ["auv/sc", "auv/ca"]


def _conductor_target(name: str, scn: Scenario, conductor: Conductor, bus: FuzzBus) -> Target:
    keys, rng = conductor.keys, random.Random(3)
    (key_expr, handler), = bus.subscriptions
    edges = _edges(scn)
    channels: list[Channel] = []
    bodies: dict[str, Callable[[], dict[str, Any]]] = {
        "ready": lambda: {"pid": rng.randint(1, 1 << 22), "zid": "abcdef"},
        "phase_done": lambda: {"k": rng.randint(0, 3), "phase": "sense", "sent": {rng.choice(edges): True}},
        "decision": lambda: {"k": rng.randint(0, 3), "edge": rng.choice(edges), "forwarded": rng.random() < 0.5},
        "received": lambda: {"k": rng.randint(0, 3), "edge": rng.choice(edges)},
        "drop": lambda: {"edge": rng.choice(edges), "reason": "bad"},
    }
    bodies["reports"] = lambda: {"items": [["decision", bodies["decision"]()], ["received", bodies["received"]()]]}
    for role in conductor.layout.roles:
        for kind, body in bodies.items():
            channels.append(Channel(keys.status(role), handler, "control", _control_template(keys, kind, body)))

    def state() -> Any:
        b = conductor.book
        return freeze({"done": b.done, "decisions": b.decisions, "received": b.received, "ready": conductor.ready,
                       "applied": (len(conductor.applied), conductor.applied[-1:])})

    return Target(name, channels, state, bus)


# ---------------------------------------------------------------------- mutations
#: Values of the wrong type (or out of range) for any field.
WRONG_VALUES: tuple[Any, ...] = (None, True, False, -1, 2**63, 2**64 - 1, -(2**63), 1.5, float("nan"), float("inf"),
                                 -float("inf"), "", "x" * 300, b"\x00\xff", [], [1, "2"], {}, {"a": 1})
#: Shapes no declared array accepts.
BAD_SHAPES: tuple[list[int], ...] = ([0, 3], [0], [0, 2], [1, 0], [3, 1, 1, 1], [], [2**62, 2], [-1, 3], [100001])


def _pack(obj: Any) -> bytes | None:
    try:
        return bytes(msgpack.packb(obj, use_bin_type=True))
    except (OverflowError, TypeError, ValueError):
        return None


def _shape_ok(shape: list[Any], want: tuple[int | None, ...]) -> bool:
    return (len(shape) == len(want) and all(isinstance(d, int) and not isinstance(d, bool) for d in shape)
            and all((d >= 1 and d <= 100_000) if w is None else d == w for d, w in zip(shape, want)))


def mutate_data(rng: random.Random, m: dict[str, Any], expected: dict[str, tuple[int | None, ...]]
                ) -> tuple[dict[str, Any] | bytes, bool | None]:
    """One mutation of a valid data packet map; returns the result and whether it is degenerate
    (None: unknown, e.g. a flipped data byte may still be valid)."""
    op = rng.randrange(14)
    if op == 0:  # another shape, data of the matching size
        name = rng.choice(sorted(m["arrays"]))
        shape = list(rng.choice(BAD_SHAPES)) if rng.random() < 0.7 else [rng.randint(0, 40) for _ in
                                                                             range(rng.randint(0, 3))]
        size = int(np.prod(shape)) if shape and all(0 <= d <= 100_000 for d in shape) else 0
        m["arrays"][name] = {"shape": shape, "data": b"\x00" * (8 * max(size, 0)) if size <= 200_000 else b""}
        want = expected.get(name)
        if not expected:  # a proxy checks only the header (and that the arrays decode)
            return m, None
        return m, not (want is not None and _shape_ok(shape, want))
    if op == 1:  # non-finite element
        name = rng.choice(sorted(m["arrays"]))
        data = bytearray(m["arrays"][name]["data"])
        if not data:
            return m, None
        i = 8 * rng.randrange(len(data) // 8)
        data[i:i + 8] = np.array([rng.choice([np.nan, np.inf, -np.inf])], "<f8").tobytes()
        m["arrays"][name]["data"] = bytes(data)
        return m, True
    if op == 2:  # data length mismatch
        name = rng.choice(sorted(m["arrays"]))
        data = m["arrays"][name]["data"]
        m["arrays"][name]["data"] = data[:-rng.randint(1, 8)] if data and rng.random() < 0.5 else data + b"\x01"
        return m, True
    if op == 3:  # a step outside the window, or not an int
        m["k"] = k = rng.choice([m["k"] + rng.randint(2, 1000), -1, -(2**63), 2**53 + 1, 2**63, 2**64 - 1,
                                 float(m["k"]), str(m["k"]), None, True, [m["k"]]])
        in_range = isinstance(k, int) and not isinstance(k, bool) and 0 <= k <= 2**53
        return m, None if (in_range and not expected) else True  # a proxy has no step window
    if op == 4:
        m["t_gen"] = rng.choice([float("nan"), float("inf"), -1.0, "0", None, [0.0]])
        return m, True
    if op == 5:  # unknown or missing top-level field
        if rng.random() < 0.5:
            m[rng.choice(["extra", "mac", "nonce", "V", "k2"])] = rng.choice(WRONG_VALUES)
        else:
            del m[rng.choice(sorted(m))]
        return m, True
    if op == 6:
        field_ = rng.choice(["run", "edge", "v", "from"])
        m[field_] = value = rng.choice([*WRONG_VALUES, "other-run", "auv/xx", "veh/99/sc", 2, "a b"])
        if field_ == "from" and isinstance(value, str) and value and " " not in value and len(value) <= 128:
            return m, None  # a well-formed sender of another edge: only authentication tells (not a shape fault)
        return m, True
    if op == 7:  # an extra, a missing, or a mistyped array
        choice = rng.randrange(4)
        if choice == 0:
            m["arrays"]["extra"] = {"shape": [1], "data": b"\x00" * 8}
            return m, True if expected else None
        elif choice == 1:
            m["arrays"].pop(rng.choice(sorted(m["arrays"])))
            return m, True if expected else None
        elif choice == 2:
            m["arrays"] = rng.choice([[], "F", None, 3])
        else:
            name = rng.choice(sorted(m["arrays"]))
            spec = m["arrays"][name]
            spec[rng.choice(["shape", "data"])] = rng.choice(WRONG_VALUES)
        return m, True
    if op == 8:  # meta of the wrong kind
        m["meta"] = rng.choice([[], None, {"status": {"x": 1}}, {"status": float("nan")}, {"a b": 1},
                                {"s": "x" * 2000}, {str(i): i for i in range(70)}])
        return m, True
    if op == 9:  # a huge array
        name = rng.choice(sorted(m["arrays"]))
        m["arrays"][name] = {"shape": [33_334, 3], "data": b"\x00" * (8 * 100_002)}
        return m, True
    packed = _pack(m) or b""
    if op == 10:  # truncated
        return packed[: rng.randrange(len(packed))] if packed else b"", True
    if op == 11:  # flipped bytes: validity unknown
        data = bytearray(packed)
        for _ in range(rng.randint(1, 4)):
            if data:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return bytes(data), None
    if op == 12:  # random bytes
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64))), None
    return _pack(rng.choice([[], 1, "x", None, [m]])) or b"\x90", True  # not a map


def mutate_control(rng: random.Random, m: dict[str, Any]) -> tuple[dict[str, Any] | bytes, bool | None]:
    """One mutation of a valid control message map (see `mutate_data`)."""
    op = rng.randrange(9)
    body = m["body"]
    if op <= 2 and body:  # a body field of the wrong type or range
        name = rng.choice(sorted(body))
        body[name] = rng.choice([*WRONG_VALUES, -5, 10**15, "auv/zz"])
        return m, _body_field_degenerate(m["kind"], name, body[name])
    if op == 3:  # an unknown body field: the clock rejects it, status messages may tolerate it
        body[rng.choice(["extra", "mac", "K"])] = rng.randint(0, 5)
        return m, True if m["kind"] in ("tick", "stop") else None
    if op == 4:  # a missing body field
        if body:
            name = rng.choice(sorted(body))
            del body[name]
            optional = m["kind"] in ("stop", "drop") or name == "all_in_terminal"  # a tick's is optional
            return m, None if optional else True
        return m, None
    if op == 5:
        m[rng.choice(["v", "run", "kind", "body", "extra"])] = rng.choice([*WRONG_VALUES, "nope", "other-run"])
        return m, True
    packed = _pack(m) or b""
    if op == 6:
        return packed[: rng.randrange(len(packed))] if packed else b"", True
    if op == 7:
        data = bytearray(packed)
        for _ in range(rng.randint(1, 4)):
            if data:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return bytes(data), None
    return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 64))), None


def _body_field_degenerate(kind: str, name: str, value: Any) -> bool | None:
    """Whether a wrong value of a body field must be rejected (None: it may be legal)."""
    is_int = isinstance(value, int) and not isinstance(value, bool)
    if name == "k":
        # negative, non-int, or far in the future: never a step of a 50-step run
        return not (is_int and 0 <= value <= 50)
    if name == "pid":
        return None if is_int else True
    if name in ("zid", "reason", "message"):
        return None if isinstance(value, str) else True
    if name in ("in_terminal", "all_in_terminal", "forwarded"):
        return not isinstance(value, bool)
    if name == "sent":
        return None if isinstance(value, dict) and not value else True
    return True


# ---------------------------------------------------------------------- driver
@dataclass
class Finding:
    """One problem: where, what, and the input (hex, shortened)."""

    target: str
    key: str
    what: str
    detail: str
    payload_hex: str


def feed(target: Target, channel: Channel, payload: bytes, degenerate: bool | None) -> Finding | None:
    """Deliver ``payload`` to ``channel``; the finding it reveals, if any.

    Parameters
    ----------
    target : Target
        The node under test.
    channel : Channel
        Where the payload goes.
    payload : bytes
        The input.
    degenerate : bool or None
        Whether the input must be rejected (None: unknown, only exceptions are findings).

    Returns
    -------
    Finding or None
        ``exception`` or ``accepted`` (see the module docstring), or None.
    """
    before = target.state() if degenerate else None
    try:
        channel.handler(channel.key, payload)
    except RunError as exc:
        if "failed:" not in str(exc):  # the conductor's protocol: a role's "error" status ends the run
            return Finding(target.name, channel.key, "exception", f"RunError: {exc}", payload[:4000].hex())
    except Exception as exc:
        return Finding(target.name, channel.key, "exception", f"{type(exc).__name__}: {exc}"[:200],
                       payload[:4000].hex())
    finally:
        target.bus.published.clear()
    if degenerate and target.state() != before:
        return Finding(target.name, channel.key, "accepted", "a degenerate input changed the node's state",
                       payload[:4000].hex())
    return None


def one_input(rng: random.Random, channel: Channel) -> tuple[bytes, bool | None] | None:
    """A random input for ``channel`` (None: it would be a valid clock tick, not delivered)."""
    m: Any = channel.template()
    try:  # one mutation: a second one could undo the first and make the label wrong
        m, degenerate = mutate_data(rng, m, channel.expected) if channel.kind == "data" else mutate_control(rng, m)
    except (KeyError, TypeError, IndexError, ValueError, AttributeError):
        return None
    payload = m if isinstance(m, bytes) else _pack(m)
    if payload is None:
        return None
    if not degenerate and not channel.deliver_valid:
        return None
    return payload, degenerate


def fuzz_target(target: Target, examples: int, seed: int) -> tuple[int, list[Finding]]:
    """``examples`` inputs spread over the target's channels; returns (inputs fed, findings)."""
    rng = random.Random(seed)
    fed, findings = 0, []
    while fed < examples:
        channel = rng.choice(target.channels)
        item = one_input(rng, channel)
        if item is None:
            continue
        fed += 1
        finding = feed(target, channel, *item)
        if finding is not None:
            findings.append(finding)
    return fed, findings


def fuzz_decoders(examples: int, seed: int) -> dict[str, tuple[int, list[str]]]:
    """`decode` and `decode_control` alone: anything but `PacketError` is a finding."""
    rng = random.Random(seed)
    out: dict[str, tuple[int, list[str]]] = {}
    keys = Keys("fuzz")
    data = Channel("", lambda k, p: None, "data", _data_template(keys, ROLE_PLANT, "auv/sc",
                                                                 lambda: {"x": _rows(rng, None, 6)}, lambda: (0, 1)),
                   {"x": (6,)})
    ctrl = Channel("", lambda k, p: None, "control", _control_template(keys, "tick", lambda: {"k": 1, "phase": "x"}))
    for name, channel, call in (
        ("decode", data, lambda p: decode(p, run_id="fuzz", edge="auv/sc", k_now=0, expected={"x": (6,)})),
        ("decode_control", ctrl, lambda p: decode_control(p, "fuzz")),
    ):
        found: list[str] = []
        fed = 0
        while fed < examples:
            item = one_input(rng, channel)
            if item is None:
                continue
            fed += 1
            try:
                call(item[0])
            except PacketError:
                pass
            except Exception as exc:
                found.append(f"{type(exc).__name__}: {exc}"[:200])
        out[name] = (fed, found)
    return out


def main(argv: list[str] | None = None) -> int:
    """Fuzz every target and both decoders; print the counts and the findings grouped by kind."""
    ap = argparse.ArgumentParser(prog="rrmpc-fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=100_000, help="inputs per target and per decoder")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", help="fuzz only targets whose name contains this")
    ap.add_argument("--json", help="also write the report here")
    args = ap.parse_args(argv)
    logging.getLogger("rrmpc").setLevel(logging.ERROR)  # every drop is a warning line: too many here
    report: dict[str, Any] = {"examples": args.examples, "seed": args.seed, "targets": {}, "decoders": {}}
    for name, (fed, found) in fuzz_decoders(args.examples, args.seed).items():
        report["decoders"][name] = {"inputs": fed, "findings": dict(Counter(found))}
        print(f"{name:28s} {fed:8d} inputs  {len(found)} findings", flush=True)
    for target in build_targets():
        if args.only and args.only not in target.name:
            continue
        t0 = time.monotonic()
        fed, findings = fuzz_target(target, args.examples, args.seed)
        groups = Counter(f"{f.what} on {f.key.split('/', 2)[-1]}: {f.detail}" for f in findings)
        examples: dict[str, str] = {}
        for f in findings:
            examples.setdefault(f"{f.what} on {f.key}: {f.detail}", f.payload_hex)
        report["targets"][target.name] = {"inputs": fed, "findings": dict(groups), "examples": examples,
                                          "wall_s": round(time.monotonic() - t0, 1)}
        print(f"{target.name:28s} {fed:8d} inputs  {len(findings)} findings  ({time.monotonic() - t0:.0f} s)",
              flush=True)
        for group, n in groups.most_common(8):
            print(f"    {n:7d}  {group}", flush=True)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(report, out, indent=1)
    bad = sum(len(t["findings"]) for t in report["targets"].values()) + sum(
        len(d["findings"]) for d in report["decoders"].values())
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
