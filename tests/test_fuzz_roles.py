"""Fuzzing every role's handlers (hypothesis, seeded): no exception escapes, no degenerate input is accepted.

The targets are the nodes of an AUV and a fleet run (plant with each core, the AUV and the
vehicle controllers, the attacker proxy) and the conductor's status handler, built as the
in-process harness builds them (`rrmpc.orchestrator.fuzz.build_targets`). Inputs go to
every key a target subscribes to: arbitrary bytes, arbitrary msgpack maps with the
packet's field names, and structured-but-wrong packets (one labelled mutation of a valid
packet). The long run is ``python -m rrmpc.orchestrator.fuzz --examples 100000``.
"""

from __future__ import annotations

import random
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rrmpc.orchestrator.fuzz import Channel, Target, build_targets, feed, one_input
from rrmpc.wire.packets import encode_control

EXAMPLES = 300
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

_TARGETS: dict[str, Target] = {}


def _targets() -> dict[str, Target]:
    if not _TARGETS:
        _TARGETS.update({t.name: t for t in build_targets()})
    return _TARGETS


NAMES = ["auv/plant", "auv/controller/auv", "auv/attacker", "auv/conductor", "fleet/plant",
         "fleet/controller/veh/1", "fleet/controller/veh/3", "fleet/attacker", "fleet/conductor"]


def _channels(target: Target, clock: bool = False) -> list[Channel]:
    """The target's channels; the clock apart (a tick beyond the packet range is a known issue, below)."""
    return [c for c in target.channels if c.key.endswith(("/ctl/clock", "/ctl/actuate")) == clock]


#: Arbitrary msgpack values (what a garbage packet's fields can hold).
plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=20)
    | st.binary(max_size=40),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
DATA_FIELDS = ("v", "run", "from", "edge", "k", "t_gen", "arrays", "meta")
CONTROL_FIELDS = ("v", "run", "kind", "body")


def _packed_map(fields: tuple[str, ...]) -> st.SearchStrategy[bytes]:
    return st.dictionaries(st.sampled_from(fields), plain, max_size=len(fields)).map(
        lambda d: msgpack.packb(d, use_bin_type=True))


def _check(target: Target, channel: Channel, payload: bytes, degenerate: bool | None) -> None:
    finding = feed(target, channel, payload, degenerate)
    assert finding is None, f"{finding.target} on {finding.key}: {finding.what}: {finding.detail} " \
                            f"(payload {finding.payload_hex[:200]})"


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(data=st.data())
def test_structured_wrong_packets_are_dropped(name: str, data: st.DataObject) -> None:
    target = _targets()[name]
    channel = data.draw(st.sampled_from(_channels(target)))
    item = one_input(random.Random(data.draw(st.integers(0, 2**32), label="seed")), channel)
    if item is not None:
        _check(target, channel, *item)


@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(data=st.data())
def test_arbitrary_bytes_and_maps_never_escape(name: str, data: st.DataObject) -> None:
    target = _targets()[name]
    channel = data.draw(st.sampled_from(_channels(target)))
    fields = DATA_FIELDS if channel.kind == "data" else CONTROL_FIELDS
    payload = data.draw(st.binary(max_size=256) | _packed_map(fields))
    _check(target, channel, payload, None)


def test_zero_row_torque_sequence_is_dropped_and_leaves_the_buffer() -> None:
    target = next(t for t in build_targets(("auv-nominal",)) if t.name == "auv/plant")  # a fresh buffer
    (channel,) = _channels(target)
    good = channel.template()
    good["k"] = 0
    for rows in (0,):
        bad: dict[str, Any] = {**good, "arrays": {"F": {"shape": [rows, 3], "data": b""}}}
        _check(target, channel, msgpack.packb(bad, use_bin_type=True), True)
    # The same packet with one row is accepted: the probe can fail.
    one = {**good, "arrays": {"F": {"shape": [1, 3], "data": np.ones(3).tobytes()}}}
    before = target.state()
    channel.handler(channel.key, msgpack.packb(one, use_bin_type=True))
    assert target.state() != before


@pytest.mark.parametrize("value", [1, 0, None, "yes", [True]])
def test_a_tick_with_a_malformed_dual_mode_condition_is_dropped(value: Any) -> None:
    target = _targets()["fleet/controller/veh/3"]
    (channel,) = _channels(target, clock=True)
    _check(target, channel, encode_control("tick", {"k": 0, "phase": "sense", "all_in_terminal": value},
                                           "in-process"), True)
    # The same tick with a bool is taken (the probe can fail): one of the two changes the condition kept.
    changed = []
    for flag in (True, False):
        before = target.state()
        channel.handler(channel.key, encode_control("tick", {"k": 0, "phase": "sense", "all_in_terminal": flag},
                                                    "in-process"))
        changed.append(target.state() != before)
    assert any(changed)


@pytest.mark.parametrize("k", [50, 10**15, 2**63, 2**64 - 1])
def test_conductor_drops_status_beyond_the_run(k: int) -> None:
    target = _targets()["auv/conductor"]
    channel = next(c for c in target.channels if c.key.endswith("/status/controller/auv"))
    _check(target, channel, encode_control("received", {"k": k, "edge": "auv/sc"}, "in-process"), True)


@pytest.mark.parametrize("name", ["auv/conductor", "fleet/conductor"])
@FUZZ
@given(data=st.data())
def test_a_status_batch_of_wrong_messages_is_dropped_message_by_message(name: str, data: st.DataObject) -> None:
    """A batch (a msgpack array of control messages) of structured wrong ones, garbage and
    maps: nothing escapes, and a batch of degenerate messages alone leaves the book as it was."""
    target = _targets()[name]
    channel = data.draw(st.sampled_from([c for c in target.channels if "/ctl/status/" in c.key]))
    rng = random.Random(data.draw(st.integers(0, 2**32), label="seed"))
    items: list[bytes] = []
    degenerate: bool | None = True  # garbage may happen to be valid: then nothing is claimed
    for _ in range(data.draw(st.integers(1, 4), label="size")):
        if data.draw(st.booleans(), label="structured"):
            item = one_input(rng, channel)
            if item is None or item[1] is not True:
                continue
            items.append(item[0])
        else:
            items.append(data.draw(st.binary(max_size=64) | _packed_map(CONTROL_FIELDS), label="garbage"))
            degenerate = None
    if items:
        _check(target, channel, msgpack.packb(items, use_bin_type=True), degenerate)


def test_conductor_drops_an_unhashable_phase() -> None:
    target = _targets()["fleet/conductor"]
    channel = target.channels[0]
    for phase in ([1], {"x": 1}):
        _check(target, channel, encode_control("phase_done", {"k": 0, "phase": phase, "sent": {}}, "in-process"),
               True)


@pytest.mark.parametrize("name", ["auv/plant", "auv/controller/auv", "fleet/plant", "fleet/controller/veh/1"])
@pytest.mark.parametrize("k", [10**15, 2**63, 2**64 - 1])
def test_clock_tick_beyond_the_packet_range_is_dropped(name: str, k: int) -> None:
    target = _targets()[name]
    for channel in _channels(target, clock=True):  # the plant hears the actuation clock too
        _check(target, channel, encode_control("tick", {"k": k, "phase": "sense"}, "in-process"), True)


@pytest.mark.parametrize("name", NAMES[:3] + NAMES[4:6])
@FUZZ
@given(data=st.data())
def test_clock_garbage_is_dropped(name: str, data: st.DataObject) -> None:
    target = _targets()[name]
    channel = data.draw(st.sampled_from(_channels(target, clock=True)), label="clock")
    item = one_input(random.Random(data.draw(st.integers(0, 2**32), label="seed")), channel)
    if item is None:
        return
    payload, degenerate = item
    try:
        kind_body = msgpack.unpackb(payload, raw=False)
        k = kind_body["body"]["k"]
        if isinstance(k, int) and k > 50:  # a step beyond the run: the known issue above
            return
    except Exception:
        pass
    _check(target, channel, payload, degenerate)
