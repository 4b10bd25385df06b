"""Key expressions: layout, validation and validity as Zenoh key expressions."""

from __future__ import annotations

import pytest
import zenoh

from rrmpc.wire import keys
from rrmpc.wire.keys import (
    Keys,
    neighbour_edge,
    parse_neighbour_edge,
    parse_vehicle_edge,
    validate_edge,
    validate_role,
    validate_run_id,
    vehicle_controller_role,
    vehicle_edge,
)

EDGES = ["auv/ca", "auv/sc", "veh/1->2", "veh/12->3", "veh/3/ca", "veh/10/sc"]
ROLES = ["plant", "attacker", "orchestrator", "controller/auv", "controller/veh/4"]


@pytest.mark.parametrize("run_id", ["a", "run-1", "R_2024-06-01_x", "x" * 64])
def test_valid_run_ids(run_id: str) -> None:
    assert validate_run_id(run_id) == run_id
    assert Keys(run_id).run_id == run_id


@pytest.mark.parametrize("run_id", ["", "x" * 65, "a/b", "a*", "a b", "a$", "a#", "ü", 3, None])
def test_invalid_run_ids(run_id: object) -> None:
    with pytest.raises(ValueError) as info:
        Keys(run_id)  # type: ignore[arg-type]
    assert "\n" not in str(info.value)


def test_layout() -> None:
    k = Keys("r1")
    assert k.tx("auv/ca") == "rrmpc/r1/data/tx/auv/ca"
    assert k.rx("veh/2->1") == "rrmpc/r1/data/rx/veh/2->1"
    assert k.tx_all() == "rrmpc/r1/data/tx/**"
    assert k.rx_all() == "rrmpc/r1/data/rx/**"
    assert k.clock() == "rrmpc/r1/ctl/clock"
    assert k.actuation_clock() == "rrmpc/r1/ctl/actuate"
    assert k.clocks() == ("rrmpc/r1/ctl/clock", "rrmpc/r1/ctl/actuate")
    assert k.status("controller/veh/3") == "rrmpc/r1/ctl/status/controller/veh/3"
    assert k.status_all() == "rrmpc/r1/ctl/status/**"
    assert k.alive("plant") == "rrmpc/r1/ctl/alive/plant"
    assert k.alive_all() == "rrmpc/r1/ctl/alive/**"
    assert k.scenario() == "rrmpc/r1/ctl/scenario"
    assert k.events("attacker") == "rrmpc/r1/ctl/events/attacker"
    assert k.events_all() == "rrmpc/r1/ctl/events/**"
    assert k.all == "rrmpc/r1/**"


def test_edge_helpers() -> None:
    assert neighbour_edge(2, 1) == "veh/2->1"
    assert parse_neighbour_edge("veh/2->1") == (2, 1)
    assert parse_neighbour_edge("auv/ca") is None
    assert parse_neighbour_edge("veh/02->1") is None
    assert parse_neighbour_edge("veh/1->1") is None
    assert vehicle_edge(3, "ca") == "veh/3/ca"
    assert parse_vehicle_edge("veh/3/sc") == (3, "sc")
    assert parse_vehicle_edge("veh/2->1") is None
    assert vehicle_controller_role(5) == "controller/veh/5"
    assert keys.AUV_CA == "auv/ca" and keys.AUV_SC == "auv/sc"


@pytest.mark.parametrize(
    "args", [(1, 1), (0, 1), (1, 0), (-1, 2), (True, 2), (1.0, 2), ("1", 2)]
)
def test_neighbour_edge_rejects(args: tuple[object, object]) -> None:
    with pytest.raises(ValueError):
        neighbour_edge(*args)  # type: ignore[arg-type]


@pytest.mark.parametrize("edge", EDGES)
def test_valid_edges(edge: str) -> None:
    assert validate_edge(edge) == edge


@pytest.mark.parametrize(
    "edge",
    ["", "auv", "auv/xx", "auv/ca/", "/auv/ca", "veh/0->1", "veh/01->2", "veh/1->1",
     "veh/1-2", "veh/1/ab", "veh/x/ca", "veh/1->2/ca", "veh/*/ca", "veh/**", "auv/$*",
     "veh/1234567->1", 7, None],
)
def test_invalid_edges(edge: object) -> None:
    with pytest.raises(ValueError) as info:
        validate_edge(edge)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("role", ROLES + ["recorder", "a.b/c-d_e"])
def test_valid_roles(role: str) -> None:
    assert validate_role(role) == role


@pytest.mark.parametrize(
    "role", ["", "/plant", "plant/", "a//b", "a/*", "a/**", "a$", "a?", "a#b", "@x", "a b",
             "x" * 129, 5],
)
def test_invalid_roles(role: object) -> None:
    with pytest.raises(ValueError):
        validate_role(role)
    with pytest.raises(ValueError):
        Keys("r").status(role)  # type: ignore[arg-type]


@pytest.mark.parametrize("edge", EDGES)
def test_edge_round_trip(edge: str) -> None:
    k = Keys("run_7")
    assert k.edge_from_tx_key(k.tx(edge)) == edge
    assert k.edge_from_rx_key(k.rx(edge)) == edge
    assert k.edge_from_tx_key(zenoh.KeyExpr(k.tx(edge))) == edge


@pytest.mark.parametrize("role", ROLES)
def test_role_round_trip(role: str) -> None:
    k = Keys("r")
    assert k.role_from_status_key(k.status(role)) == role
    assert k.role_from_alive_key(k.alive(role)) == role
    assert k.role_from_events_key(k.events(role)) == role


@pytest.mark.parametrize(
    "key",
    ["rrmpc/r/data/rx/auv/ca", "rrmpc/other/data/tx/auv/ca", "rrmpc/r/data/tx/auv/zz",
     "rrmpc/r/data/tx/", "rrmpc/r/data/tx/**", "foo"],
)
def test_edge_from_tx_key_rejects(key: str) -> None:
    with pytest.raises(ValueError):
        Keys("r").edge_from_tx_key(key)


def test_every_key_is_a_valid_zenoh_key_expr() -> None:
    k = Keys("run-1_A")
    built = [k.tx_all(), k.rx_all(), k.all, k.clock(), k.status_all(), k.alive_all(),
             k.scenario(), k.events_all()]
    built += [k.tx(e) for e in EDGES] + [k.rx(e) for e in EDGES]
    built += [f(r) for r in ROLES for f in (k.status, k.alive, k.events)]
    for key in built:
        assert str(zenoh.KeyExpr(key)) == key  # already canonical: no rewriting by zenoh


def test_tx_all_matches_every_tx_key_only() -> None:
    k = Keys("r")
    wild = zenoh.KeyExpr(k.tx_all())
    for e in EDGES:
        assert wild.intersects(zenoh.KeyExpr(k.tx(e)))
        assert not wild.intersects(zenoh.KeyExpr(k.rx(e)))
    assert not wild.intersects(zenoh.KeyExpr(Keys("r2").tx("auv/ca")))
