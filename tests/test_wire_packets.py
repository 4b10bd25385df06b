"""Packet codec: round trips, every rejection reason, and fuzzing (only PacketError escapes)."""

from __future__ import annotations

import logging
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rrmpc.wire.errors import PacketError
from rrmpc.wire.packets import (
    MAX_CONTROL_DEPTH,
    MAX_CONTROL_ITEMS,
    SCHEMA_VERSION,
    DataPacket,
    DropCounter,
    _check_plain,
    _is_plain,
    decode,
    decode_control,
    encode,
    encode_control,
)

RUN = "run1"


def make_packet(**over: Any) -> DataPacket:
    fields: dict[str, Any] = dict(
        run_id=RUN,
        sender="controller/auv",
        edge="auv/ca",
        k=15,
        t_gen=1.5,
        arrays={"F": np.arange(24.0).reshape(8, 3), "x": np.array([1.0, -2.5])},
        meta={"n": 3, "ok": True, "mode": "dual", "gain": 0.5},
    )
    fields.update(over)
    return DataPacket(**fields)


def raw_map(**over: Any) -> dict[str, Any]:
    """The msgpack map of a valid packet, with fields overridden (``None`` deletes)."""
    obj = msgpack.unpackb(encode(make_packet()), raw=False)
    for key, value in over.items():
        if value is None:
            obj.pop(key, None)
        else:
            obj[key] = value
    return obj


def arr(shape: list[int], values: list[float] | None = None) -> dict[str, Any]:
    n = int(np.prod(shape)) if shape else 1
    data = np.asarray(values if values is not None else np.zeros(n), dtype="<f8").tobytes()
    return {"shape": shape, "data": data}


def reason_of(raw: bytes, **kw: Any) -> str:
    kw.setdefault("run_id", RUN)
    with pytest.raises(PacketError) as info:
        decode(raw, **kw)
    return info.value.reason


# -- round trips ------------------------------------------------------------


def test_round_trip() -> None:
    p = make_packet()
    q = decode(encode(p), run_id=RUN, edge="auv/ca", k_now=15, expected={"F": (None, 3), "x": (2,)})
    assert q == p
    assert q.arrays["F"].dtype == np.float64 and q.arrays["F"].shape == (8, 3)
    assert not q.arrays["F"].flags.writeable
    with pytest.raises(ValueError):
        q.arrays["F"][0, 0] = 1.0
    assert q.meta == p.meta and isinstance(q.meta["ok"], bool)


@pytest.mark.parametrize("shape", [(), (0,), (1,), (5,), (2, 3), (2, 0, 4), (3, 4, 5)])
def test_round_trip_shapes(shape: tuple[int, ...]) -> None:
    a = np.random.default_rng(0).normal(size=shape)
    p = make_packet(arrays={"a": a}, meta={})
    q = decode(encode(p), run_id=RUN)
    assert q.arrays["a"].shape == shape
    np.testing.assert_array_equal(q.arrays["a"], a)


def test_round_trip_non_contiguous_and_big_endian() -> None:
    a = np.arange(12.0).reshape(3, 4).T  # Fortran order view
    b = np.arange(3.0).astype(">f8")
    q = decode(encode(make_packet(arrays={"a": a, "b": b})), run_id=RUN)
    np.testing.assert_array_equal(q.arrays["a"], a)
    np.testing.assert_array_equal(q.arrays["b"], b)


def test_wire_format_is_the_documented_map() -> None:
    obj = msgpack.unpackb(encode(make_packet()), raw=False)
    assert set(obj) == {"v", "run", "from", "edge", "k", "t_gen", "arrays", "meta"}
    assert obj["v"] == SCHEMA_VERSION == 1
    assert obj["from"] == "controller/auv"
    assert obj["arrays"]["F"]["shape"] == [8, 3]
    assert obj["arrays"]["F"]["data"] == np.arange(24.0).astype("<f8").tobytes()


def test_packet_is_frozen_and_copies_arrays() -> None:
    src = np.zeros(3)
    p = make_packet(arrays={"a": src})
    src[0] = 9.0
    assert p.arrays["a"][0] == 0.0
    with pytest.raises(AttributeError):
        p.k = 3  # type: ignore[misc]


def test_equality() -> None:
    assert make_packet() == make_packet()
    assert make_packet() != make_packet(k=16)
    assert make_packet() != make_packet(arrays={"F": np.zeros((8, 3)), "x": np.array([1.0, -2.5])})
    assert make_packet(arrays={"a": np.zeros(2)}) != make_packet(arrays={"a": np.zeros((1, 2))})


def test_zbytes_like_payload_accepted() -> None:
    class FakeZBytes:
        def __init__(self, b: bytes) -> None:
            self._b = b

        def to_bytes(self) -> bytes:
            return self._b

    assert decode(FakeZBytes(encode(make_packet())), run_id=RUN) == make_packet()  # type: ignore[arg-type]


# -- construction rejects bad packets (sender side) -----------------------------


@pytest.mark.parametrize(
    "over",
    [
        {"run_id": "bad run"},
        {"sender": "a/*"},
        {"edge": "auv/xx"},
        {"k": -1},
        {"k": 1.0},
        {"k": True},
        {"t_gen": float("nan")},
        {"t_gen": -0.1},
        {"arrays": {"F": np.array([1.0, np.inf])}},
        {"arrays": {"F": np.zeros((2, 2, 2, 2))}},
        {"arrays": {"F": np.zeros(100_001)}},
        {"arrays": {"F": ["a"]}},
        {"arrays": {"": np.zeros(1)}},
        {"meta": {"x": [1]}},
        {"meta": {"x": float("inf")}},
        {"meta": {1: 2}},
    ],
)
def test_construction_rejects(over: dict[str, Any]) -> None:
    with pytest.raises(PacketError):
        make_packet(**over)


# -- every decode rejection reason --------------------------------------------


def test_reason_too_large() -> None:
    assert reason_of(b"\x00" * 2_000_000) == "payload too large (2000000 bytes)"
    assert reason_of(encode(make_packet()), max_bytes=10).startswith("payload too large")


def test_reason_not_bytes() -> None:
    assert reason_of("text").startswith("payload is not bytes")  # type: ignore[arg-type]


@pytest.mark.parametrize("raw", [b"", b"\xc1", b"\x92\x01", b"\x81\xa1v", b"\xa3\xff\xfe\xfd"])
def test_reason_not_msgpack(raw: bytes) -> None:
    assert reason_of(raw).startswith("not valid msgpack")


def test_reason_trailing_garbage() -> None:
    assert reason_of(encode(make_packet()) + b"\x00").startswith("not valid msgpack")


@pytest.mark.parametrize("value", [[1, 2], 3, "x", None, b"bytes"])
def test_reason_not_a_map(value: object) -> None:
    assert reason_of(msgpack.packb(value)) == "not a msgpack map"


def test_reason_version() -> None:
    assert reason_of(msgpack.packb(raw_map(v=7))) == "wrong schema version 7"
    assert reason_of(msgpack.packb(raw_map(v="1"))) == "wrong schema version '1'"
    assert reason_of(msgpack.packb(raw_map(v=None))) == "missing field 'v'"


def test_reason_unknown_and_missing_field() -> None:
    assert reason_of(msgpack.packb(raw_map(x=1))) == "unknown field 'x'"
    for name in ("run", "from", "edge", "k", "t_gen", "arrays", "meta"):
        assert reason_of(msgpack.packb(raw_map(**{name: None}))) == f"missing field '{name}'"


def test_reason_non_str_map_key() -> None:
    obj = raw_map()
    obj[1] = 2
    assert reason_of(msgpack.packb(obj)).startswith("not valid msgpack")


def test_reason_run_mismatch() -> None:
    assert reason_of(encode(make_packet()), run_id="other") == "run id mismatch"
    assert reason_of(msgpack.packb(raw_map(run=5))) == "run id mismatch"


def test_reason_sender_and_edge() -> None:
    assert reason_of(msgpack.packb(raw_map(**{"from": "a/**"}))).startswith("bad sender:")
    assert reason_of(msgpack.packb(raw_map(edge="auv/zz"))).startswith("bad edge:")
    assert reason_of(encode(make_packet()), edge="auv/sc") == (
        "edge mismatch (got auv/ca, expected auv/sc)"
    )


def test_reason_step() -> None:
    raw = encode(make_packet(k=12))
    assert reason_of(raw, k_now=15) == "step 12 is in the past (now 15)"
    assert decode(raw, run_id=RUN, k_now=15, max_past_steps=3).k == 12
    assert decode(raw, run_id=RUN, k_now=1000, max_past_steps=None).k == 12
    assert reason_of(raw, k_now=10) == "step 12 is too far in the future (now 10)"
    assert decode(raw, run_id=RUN, k_now=10, max_future_steps=2).k == 12
    assert decode(raw, run_id=RUN, k_now=11).k == 12
    assert reason_of(msgpack.packb(raw_map(k=-1))) == "step -1 out of range"
    assert reason_of(msgpack.packb(raw_map(k=1.0))) == "step k must be an int, got float"
    assert reason_of(msgpack.packb(raw_map(k=True))) == "step k must be an int, got bool"


def test_reason_t_gen() -> None:
    assert reason_of(msgpack.packb(raw_map(t_gen=float("nan")))) == "non-finite t_gen"
    assert reason_of(msgpack.packb(raw_map(t_gen=-1.0))) == "negative t_gen -1.0"
    assert reason_of(msgpack.packb(raw_map(t_gen="0"))) == "t_gen must be a number, got str"
    assert decode(msgpack.packb(raw_map(t_gen=2)), run_id=RUN).t_gen == 2.0


@pytest.mark.parametrize(
    "spec, reason",
    [
        (arr([2], [1.0, float("nan")]), "non-finite value in array 'F'"),
        (arr([2], [1.0, float("-inf")]), "non-finite value in array 'F'"),
        ({"shape": [2, 2, 2, 2], "data": b"\0" * 128}, "array 'F' has 4 dims (max 3)"),
        ({"shape": [1000, 1000], "data": b""}, "array 'F' has 1000000 elements (max 100000)"),
        ({"shape": [2**63, 0], "data": b""}, "array 'F' has a dimension out of range"),
        ({"shape": [-1], "data": b""}, "array 'F' has a dimension out of range"),
        ({"shape": [2], "data": b"\0" * 15}, "array 'F' has 15 data bytes, shape needs 16"),
        ({"shape": [2], "data": "ab"}, "array 'F' data is not bytes"),
        ({"shape": [2.0], "data": b"\0" * 16}, "array 'F' shape is not a list of ints"),
        ({"shape": [True], "data": b"\0" * 8}, "array 'F' shape is not a list of ints"),
        ({"shape": 2, "data": b"\0" * 16}, "array 'F' shape is not a list of ints"),
        ({"shape": [2]}, "array 'F' is not a {shape, data} map"),
        ({"shape": [2], "data": b"\0" * 16, "x": 1}, "array 'F' is not a {shape, data} map"),
        ([1.0, 2.0], "array 'F' is not a {shape, data} map"),
    ],
)
def test_reason_bad_array(spec: object, reason: str) -> None:
    assert reason_of(msgpack.packb(raw_map(arrays={"F": spec}))) == reason


def test_reason_arrays_container() -> None:
    assert reason_of(msgpack.packb(raw_map(arrays=[1]))) == "arrays is not a map"
    many = {f"a{i}": arr([1]) for i in range(65)}
    assert reason_of(msgpack.packb(raw_map(arrays=many))) == "65 arrays (max 64)"
    assert reason_of(msgpack.packb(raw_map(arrays={"1bad": arr([1])}))) == "invalid array name '1bad'"


def test_reason_expected_shapes() -> None:
    raw = encode(make_packet(arrays={"F": np.zeros((8, 2))}))
    assert reason_of(raw, expected={"F": (None, 3)}) == "array 'F' has shape (8, 2), expected (None, 3)"
    assert reason_of(raw, expected={"F": (8,)}) == "array 'F' has shape (8, 2), expected (8,)"
    assert reason_of(raw, expected={"F": (8, 2), "x": (2,)}) == "missing array 'x'"
    assert reason_of(raw, expected={}) == "unexpected array 'F'"
    assert decode(raw, run_id=RUN, expected={"F": (8, None)}).arrays["F"].shape == (8, 2)
    assert decode(raw, run_id=RUN, expected={"F": (None, None)}).arrays["F"].shape == (8, 2)


@pytest.mark.parametrize(
    "meta, reason",
    [
        ([1], "meta is not a map"),
        ({"x": [1]}, "meta 'x' has type list"),
        ({"x": None}, "meta 'x' has type NoneType"),
        ({"x": b"b"}, "meta 'x' has type bytes"),
        ({"x": float("nan")}, "non-finite value in meta 'x'"),
        ({"x": "s" * 1025}, "meta 'x' string too long (1025 chars)"),
        ({"": 1}, "invalid meta name ''"),
        ({f"m{i}": 1 for i in range(65)}, "meta has 65 entries (max 64)"),
    ],
)
def test_reason_bad_meta(meta: object, reason: str) -> None:
    assert reason_of(msgpack.packb(raw_map(meta=meta))) == reason


def test_error_codes_are_categories() -> None:
    with pytest.raises(PacketError) as info:
        decode(encode(make_packet(k=12)), run_id=RUN, k_now=15)
    assert info.value.code == "past_step"
    assert isinstance(info.value, ValueError)


# -- fuzz: random bytes and mutations raise only PacketError ------------------

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=24),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
    max_leaves=12,
)


def _try_decode(raw: bytes, **kw: Any) -> None:
    try:
        p = decode(raw, run_id=RUN, **kw)
    except PacketError as exc:
        assert exc.reason and "\n" not in exc.reason
    else:
        assert isinstance(p, DataPacket)
        for a in p.arrays.values():
            assert a.dtype == np.float64 and not a.flags.writeable and np.isfinite(a).all()


@FUZZ
@given(st.binary(max_size=512))
def test_fuzz_random_bytes(raw: bytes) -> None:
    _try_decode(raw)
    try:
        decode_control(raw, RUN)
    except PacketError:
        pass


@FUZZ
@given(st.data())
def test_fuzz_byte_mutations(data: st.DataObject) -> None:
    raw = bytearray(encode(make_packet()))
    for _ in range(data.draw(st.integers(1, 8))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        pos = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if op == "flip" and raw:
            raw[pos] = data.draw(st.integers(0, 255))
        elif op == "cut":
            del raw[pos : pos + data.draw(st.integers(1, 16))]
        else:
            raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
    _try_decode(bytes(raw), k_now=15, expected={"F": (None, 3), "x": (2,)})


@FUZZ
@given(
    st.sampled_from(["v", "run", "from", "edge", "k", "t_gen", "arrays", "meta", "extra"]),
    plain,
)
def test_fuzz_field_mutations(name: str, value: object) -> None:
    obj = raw_map()
    obj[name] = value
    try:
        raw = msgpack.packb(obj)
    except (OverflowError, ValueError, TypeError):
        return  # not representable in msgpack at all
    _try_decode(raw, k_now=15, edge="auv/ca", expected={"F": (None, 3), "x": (2,)})


@FUZZ
@given(st.sampled_from(["F", "x", "new"]), st.sampled_from(["shape", "data", "spec"]), plain)
def test_fuzz_array_mutations(name: str, part: str, value: object) -> None:
    obj = raw_map()
    if part == "spec":
        obj["arrays"][name] = value
    else:
        obj["arrays"].setdefault(name, {"shape": [1], "data": b"\0" * 8})[part] = value
    try:
        raw = msgpack.packb(obj)
    except (OverflowError, ValueError, TypeError):
        return
    _try_decode(raw, expected={"F": (None, 3), "x": (2,)})
    _try_decode(raw)


# -- control messages ----------------------------------------------------------


def test_control_round_trip() -> None:
    body = {"k": 3, "t": 0.3, "roles": ["plant", "attacker"], "ok": True, "none": None,
            "blob": b"\x00\x01", "nested": {"a": {"b": [1, 2.5]}}}
    assert decode_control(encode_control("step", body, RUN), RUN) == ("step", body)


def test_control_tuple_becomes_list() -> None:
    assert decode_control(encode_control("x", {"a": (1, 2)}, RUN), RUN) == ("x", {"a": [1, 2]})


@pytest.mark.parametrize(
    "kind, body",
    [
        ("", {}),
        ("a b", {}),
        ("k", [1]),
        ("k", {1: 2}),
        ("k", {"a": float("nan")}),
        ("k", {"a": object()}),
        ("k", {"a": 2**64}),
        ("k", {"a": np.int64(1)}),
        ("k", {"a": {"b": {"c": {"d": {"e": {"f": {"g": {"h": {"i": {"j": 1}}}}}}}}}}),
    ],
)
def test_encode_control_rejects(kind: str, body: Any) -> None:
    with pytest.raises(PacketError):
        encode_control(kind, body, RUN)


def test_encode_control_rejects_bad_run() -> None:
    with pytest.raises(PacketError):
        encode_control("k", {}, "bad run")


def _ctl(**over: Any) -> bytes:
    obj: dict[str, Any] = {"v": 1, "run": RUN, "kind": "clock", "body": {"k": 1}}
    for key, value in over.items():
        if value is None:
            obj.pop(key)
        else:
            obj[key] = value
    return msgpack.packb(obj)


@pytest.mark.parametrize(
    "raw, reason",
    [
        (b"\xc1", "not valid msgpack"),
        (msgpack.packb([1]), "not a msgpack map"),
        (_ctl(v=2), "wrong schema version 2"),
        (_ctl(extra=1), "unknown field 'extra'"),
        (_ctl(body=None), "missing field 'body'"),
        (_ctl(run="zzz"), "run id mismatch"),
        (_ctl(kind=3), "invalid control kind 3"),
        (_ctl(body=[1]), "control body is not a map"),
        (_ctl(body={"a": float("inf")}), "non-finite value at body.'a'"),
        (b"\x00" * 2_000_000, "payload too large (2000000 bytes)"),
    ],
)
def test_decode_control_rejects(raw: bytes, reason: str) -> None:
    with pytest.raises(PacketError) as info:
        decode_control(raw, RUN)
    assert info.value.reason.startswith(reason)


@FUZZ
@given(st.sampled_from(["v", "run", "kind", "body", "extra"]), plain)
def test_fuzz_control_mutations(name: str, value: object) -> None:
    obj: dict[str, Any] = {"v": 1, "run": RUN, "kind": "clock", "body": {"k": 1}}
    obj[name] = value
    try:
        raw = msgpack.packb(obj)
    except (OverflowError, ValueError, TypeError):
        return
    try:
        kind, body = decode_control(raw, RUN)
    except PacketError:
        return
    assert isinstance(kind, str) and isinstance(body, dict)


def _deep(depth: int) -> dict[str, Any]:
    body: dict[str, Any] = {"leaf": 1}
    for _ in range(depth):
        body = {"a": body}
    return body


_bodies = st.dictionaries(
    st.text(max_size=6),
    st.recursive(
        st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8)
        | st.binary(max_size=8) | st.builds(np.float64, st.floats()) | st.just(object()),
        lambda kids: st.lists(kids, max_size=4) | st.tuples(kids, kids)
        | st.dictionaries(st.text(max_size=6) | st.integers(0, 3), kids, max_size=4),
        max_leaves=16,
    ),
    max_size=4,
) | st.integers(0, 12).map(_deep)


@FUZZ
@given(_bodies)
def test_the_fast_body_check_accepts_only_what_the_full_check_accepts(body: dict[str, Any]) -> None:
    # The control bodies' check (`_check_body`) settles the common case in one flat pass and
    # leaves every other body to the full check: the fast pass may only say yes where the
    # full check does, and says yes for every body of built-in types the full check accepts.
    try:
        _check_plain(body, 0, [MAX_CONTROL_ITEMS], "body")
        accepted = True
    except PacketError:
        accepted = False
    if _is_plain(body):
        assert accepted

    def builtin(v: object) -> bool:
        if isinstance(v, dict) and type(v) is dict:
            return all(builtin(x) for x in v.values())
        if isinstance(v, list | tuple) and type(v) in (list, tuple):
            return all(builtin(x) for x in v)
        return type(v) in (float, int, str, bytes, bool, type(None))

    if accepted and builtin(body):
        assert _is_plain(body)


def test_the_fast_body_check_counts_items_and_depth_as_the_full_check() -> None:
    assert _is_plain(_deep(MAX_CONTROL_DEPTH - 1)) and not _is_plain(_deep(MAX_CONTROL_DEPTH))
    with pytest.raises(PacketError, match="nested too deep"):
        _check_plain(_deep(MAX_CONTROL_DEPTH), 0, [MAX_CONTROL_ITEMS], "body")
    wide = {"a": [0] * (MAX_CONTROL_ITEMS - 2)}  # the body, the list and its items
    assert _is_plain(wide)
    wide["a"].append(0)
    assert not _is_plain(wide)
    with pytest.raises(PacketError, match="too many items"):
        encode_control("k", wide, RUN)


# -- drop counter ---------------------------------------------------------------


def test_drop_counter_counts_and_rate_limits(caplog: pytest.LogCaptureFixture) -> None:
    drops = DropCounter(first_n=3, every_m=10)
    err = PacketError("step 12 is in the past (now 15)", "past_step")
    with caplog.at_level(logging.WARNING, logger="rrmpc.wire"):
        for _ in range(25):
            drops.drop("auv/ca", err)
        drops.drop("veh/2->1", "deadline missed", code="late")
    lines = [r.getMessage() for r in caplog.records]
    # first 3 of past_step, then the 13th and 23rd, plus the first "late"
    assert len(lines) == 6
    assert lines[0] == "dropped packet on auv/ca: step 12 is in the past (now 15)"
    assert lines[-1] == "dropped packet on veh/2->1: deadline missed"
    assert all(r.levelno == logging.WARNING for r in caplog.records)
    assert drops.total == 26
    assert drops.count(edge="auv/ca") == 25
    assert drops.count(reason="late") == 1
    assert drops.count(edge="auv/ca", reason="late") == 0
    assert drops.as_dict() == {
        "total": 26,
        "by_reason": {"late": 1, "past_step": 25},
        "by_edge": {"auv/ca": 25, "veh/2->1": 1},
        "by_edge_reason": {"auv/ca": {"past_step": 25}, "veh/2->1": {"late": 1}},
    }


def test_drop_counter_from_decode() -> None:
    drops = DropCounter()
    try:
        decode(b"garbage", run_id=RUN)
    except PacketError as exc:
        drops.drop("auv/sc", exc)
    assert drops.as_dict()["by_reason"] == {"not_msgpack": 1}
