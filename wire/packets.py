"""Packet schemas and the msgpack codec, with defensive decoding.

Data packet (schema version 1), a msgpack map with exactly these fields::

    {"v": 1, "run": str, "from": role, "edge": edge id, "k": int >= 0,
     "t_gen": float >= 0 (s since the run's t=0; simulated time in lockstep),
     "arrays": {name: {"shape": [int, ...], "data": bytes (little-endian float64)}},
     "meta": {str: int | float | str | bool}}

Control message (schema version 1)::

    {"v": 1, "run": str, "kind": str, "body": {str: plain msgpack value}}

Authenticated packets (schema version 2, every packet of a secure run): the same maps with
``"v": 2`` and a ``"nonce"`` (the run's 16 random bytes); control messages also carry
``"from"`` (the sender role). On the wire each is ``msgpack || HMAC-SHA256 tag``
(`rrmpc.wire.auth`). Given a `KeyRing`, ``decode``/``decode_control`` verify the tag
before anything else, then require version 2, the run's nonce and the verified sender
in ``"from"``; any failure is a ``PacketError`` with code ``forged``.

``decode``/``decode_control`` validate everything and raise only
``PacketError``: a receiver drops the packet, counts it in a ``DropCounter``
and carries on, exactly as if the packet had been lost (thesis Remarks 2, 6).
"""

from __future__ import annotations

import logging
import math
import re
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from rrmpc.wire import keys as _keys
from rrmpc.wire.auth import FORGED, TAG_SIZE, KeyRing, generate_keyrings
from rrmpc.wire.checks import is_int, is_number
from rrmpc.wire.errors import PacketError

__all__ = [
    "SCHEMA_VERSION",
    "MAX_NDIM",
    "MAX_ARRAY_SIZE",
    "DataPacket",
    "encode",
    "decode",
    "encode_control",
    "decode_control",
    "peek",
    "DropCounter",
    "peek_step",
    "warm_up",
]

SCHEMA_VERSION = 1
#: Schema version of authenticated packets (header with nonce, MAC appended).
AUTH_SCHEMA_VERSION = 2
MAX_NDIM = 3
MAX_ARRAY_SIZE = 100_000
MAX_ARRAYS = 64
MAX_META = 64
MAX_NAME_LEN = 64
MAX_META_STR_LEN = 1024
MAX_STEP = 2**53  # far beyond any run; keeps k exactly representable everywhere
MAX_CONTROL_DEPTH = 8
MAX_CONTROL_ITEMS = 100_000

_FIELDS = ("v", "run", "from", "edge", "k", "t_gen", "arrays", "meta")
_CONTROL_FIELDS = ("v", "run", "kind", "body")
_AUTH_FIELDS = ("v", "run", "nonce", "from", "edge", "k", "t_gen", "arrays", "meta")
_AUTH_CONTROL_FIELDS = ("v", "run", "nonce", "from", "kind", "body")
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]{0,63}")
_F64 = np.dtype("<f8")

Shape = tuple[int | None, ...]
MetaValue = int | float | str | bool


def _short(value: object, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."






def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise PacketError(f"invalid {what} name {_short(name)}", "bad_name")
    return name


def _freeze_array(name: str, value: object) -> np.ndarray:
    """Validated read-only float64 copy of ``value`` (used on both encode and decode)."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise PacketError(f"array '{name}' is not numeric ({type(exc).__name__})", "bad_array") from None
    if arr.ndim > MAX_NDIM:
        raise PacketError(f"array '{name}' has {arr.ndim} dims (max {MAX_NDIM})", "bad_array")
    if arr.size > MAX_ARRAY_SIZE:
        raise PacketError(f"array '{name}' has {arr.size} elements (max {MAX_ARRAY_SIZE})", "bad_array")
    if not np.all(np.isfinite(arr)):
        raise PacketError(f"non-finite value in array '{name}'", "non_finite")
    arr.setflags(write=False)
    return arr


def _check_meta(meta: object) -> dict[str, MetaValue]:
    if not isinstance(meta, Mapping):
        raise PacketError("meta is not a map", "bad_meta")
    if len(meta) > MAX_META:
        raise PacketError(f"meta has {len(meta)} entries (max {MAX_META})", "bad_meta")
    out: dict[str, MetaValue] = {}
    for key, value in meta.items():
        _check_name(key, "meta")
        if isinstance(value, bool) or is_int(value):
            if is_int(value) and not -(2**63) <= value < 2**64:
                raise PacketError(f"meta '{key}' integer out of range", "bad_meta")
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise PacketError(f"non-finite value in meta '{key}'", "non_finite")
        elif isinstance(value, str):
            if len(value) > MAX_META_STR_LEN:
                raise PacketError(f"meta '{key}' string too long ({len(value)} chars)", "bad_meta")
        else:
            raise PacketError(f"meta '{key}' has type {type(value).__name__}", "bad_meta")
        out[key] = value
    return out


def _check_step(k: object) -> int:
    if not is_int(k):
        raise PacketError(f"step k must be an int, got {type(k).__name__}", "bad_field")
    if not 0 <= k <= MAX_STEP:
        raise PacketError(f"step {k} out of range", "bad_field")
    return k


def _check_t_gen(t: object) -> float:
    if not is_number(t):
        raise PacketError(f"t_gen must be a number, got {type(t).__name__}", "bad_field")
    try:
        t = float(t)
    except OverflowError:
        raise PacketError("t_gen out of range", "bad_field") from None
    if not math.isfinite(t):
        raise PacketError("non-finite t_gen", "non_finite")
    if t < 0.0:
        raise PacketError(f"negative t_gen {t}", "bad_field")
    return t


def _wrap(fn: Any, value: object, what: str) -> str:
    try:
        return fn(value)
    except ValueError as exc:
        raise PacketError(f"bad {what}: {exc}", f"bad_{what.replace(' ', '_')}") from None


@dataclass(frozen=True, eq=False)
class DataPacket:
    """One data-plane packet: what ``sender`` generated for step ``k`` on ``edge``.

    Construction validates and freezes: arrays become read-only float64 copies,
    so a packet can be shared between threads and compared safely.
    """

    run_id: str
    sender: str
    edge: str
    k: int
    t_gen: float
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, MetaValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _wrap(_keys.validate_run_id, self.run_id, "run id")
        _wrap(_keys.validate_role, self.sender, "sender")
        _wrap(_keys.validate_edge, self.edge, "edge")
        object.__setattr__(self, "k", _check_step(self.k))
        object.__setattr__(self, "t_gen", _check_t_gen(self.t_gen))
        if not isinstance(self.arrays, Mapping):
            raise PacketError("arrays is not a map", "bad_array")
        if len(self.arrays) > MAX_ARRAYS:
            raise PacketError(f"{len(self.arrays)} arrays (max {MAX_ARRAYS})", "bad_array")
        frozen = {_check_name(n, "array"): _freeze_array(n, a) for n, a in self.arrays.items()}
        object.__setattr__(self, "arrays", frozen)
        object.__setattr__(self, "meta", _check_meta(self.meta))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DataPacket):
            return NotImplemented
        return (
            (self.run_id, self.sender, self.edge, self.k, self.t_gen, self.meta)
            == (other.run_id, other.sender, other.edge, other.k, other.t_gen, other.meta)
            and self.arrays.keys() == other.arrays.keys()
            and all(
                a.shape == other.arrays[n].shape and np.array_equal(a, other.arrays[n])
                for n, a in self.arrays.items()
            )
        )

    __hash__ = None  # type: ignore[assignment]  # holds dicts of arrays


def encode(packet: DataPacket, ring: KeyRing | None = None) -> bytes:
    """msgpack bytes of ``packet`` (already validated at construction).

    Parameters
    ----------
    packet : DataPacket
        The packet; with ``ring``, its sender must be the ring's role.
    ring : KeyRing, optional
        Sign it (schema version 2, the run's nonce, MAC appended); None: unauthenticated.

    Returns
    -------
    bytes
        What goes on the wire.
    """
    if not isinstance(packet, DataPacket):
        raise TypeError(f"encode() takes a DataPacket, got {type(packet).__name__}")
    arrays = {
        name: {"shape": list(a.shape), "data": a.astype(_F64, copy=False).tobytes()}
        for name, a in packet.arrays.items()
    }
    obj: dict[str, Any] = {"v": SCHEMA_VERSION, "run": packet.run_id}
    if ring is not None:
        _check_signer(ring, packet.sender, packet.run_id)
        obj = {"v": AUTH_SCHEMA_VERSION, "run": packet.run_id, "nonce": ring.nonce}
    obj.update({"from": packet.sender, "edge": packet.edge, "k": packet.k, "t_gen": packet.t_gen,
                "arrays": arrays, "meta": packet.meta})
    body = msgpack.packb(obj, use_bin_type=True)
    return body if ring is None else ring.sign(body)


def _check_signer(ring: KeyRing, sender: str, run_id: str) -> None:
    if ring.role != sender or ring.run_id != run_id:
        raise ValueError(f"the key ring of {ring.role} (run {ring.run_id}) cannot sign for {sender} (run {run_id})")


def _as_bytes(raw: object, max_bytes: int) -> bytes:
    if hasattr(raw, "to_bytes") and not isinstance(raw, (bytes, bytearray, memoryview)):
        try:
            raw = raw.to_bytes()  # zenoh.ZBytes
        except Exception:
            raise PacketError("payload is not bytes", "not_bytes") from None
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise PacketError(f"payload is not bytes ({type(raw).__name__})", "not_bytes")
    size = memoryview(raw).nbytes
    if size > max_bytes:
        raise PacketError(f"payload too large ({size} bytes)", "too_large")
    return bytes(raw)


def _authenticate(raw: object, ring: KeyRing, senders: tuple[str, ...], where: str,
                  max_bytes: int) -> tuple[bytes, str]:
    """Tag first: the verified body and sender, or a ``forged`` PacketError."""
    return ring.open(_as_bytes(raw, max_bytes), senders, where)


def _check_auth_header(obj: dict[str, Any], ring: KeyRing, sender: str) -> None:
    """After the MAC: version 2, this run's nonce, and the verified sender in "from"."""
    if obj.get("v") != AUTH_SCHEMA_VERSION or isinstance(obj.get("v"), bool):
        raise PacketError(f"forged packet: schema version {_short(obj.get('v'))} is not authenticated", FORGED)
    if obj.get("nonce") != ring.nonce:
        raise PacketError("forged packet: nonce of another run", FORGED)
    if obj.get("from") != sender:
        raise PacketError(f"forged packet: claims sender {_short(obj.get('from'))}, signed by {sender}", FORGED)


def _unpack_map(raw: object, max_bytes: int) -> dict[str, Any]:
    raw = _as_bytes(raw, max_bytes)
    try:
        obj = msgpack.unpackb(
            raw,
            raw=False,
            use_list=True,
            strict_map_key=True,
            timestamp=0,
        )
    except Exception as exc:  # msgpack raises a zoo of types; all mean "garbage"
        raise PacketError(f"not valid msgpack ({type(exc).__name__})", "not_msgpack") from None
    if not isinstance(obj, dict):
        raise PacketError("not a msgpack map", "not_map")
    return obj


def _check_envelope(obj: dict[str, Any], fields: tuple[str, ...], run_id: str,
                    version: int = SCHEMA_VERSION) -> None:
    if "v" not in obj:
        raise PacketError("missing field 'v'", "missing_field")
    v = obj["v"]
    if not is_int(v) or v != version:
        raise PacketError(f"wrong schema version {_short(v)}", "version")
    for name in obj:
        if name not in fields:
            raise PacketError(f"unknown field {_short(name)}", "unknown_field")
    for name in fields:
        if name not in obj:
            raise PacketError(f"missing field '{name}'", "missing_field")
    if not isinstance(obj["run"], str) or obj["run"] != run_id:
        raise PacketError("run id mismatch", "run_mismatch")


def _decode_array(name: str, spec: object) -> np.ndarray:
    if not isinstance(spec, dict) or set(spec) != {"shape", "data"}:
        raise PacketError(f"array '{name}' is not a {{shape, data}} map", "bad_array")
    shape, data = spec["shape"], spec["data"]
    if not isinstance(shape, list) or not all(is_int(d) for d in shape):
        raise PacketError(f"array '{name}' shape is not a list of ints", "bad_array")
    if len(shape) > MAX_NDIM:
        raise PacketError(f"array '{name}' has {len(shape)} dims (max {MAX_NDIM})", "bad_array")
    if any(d < 0 or d > MAX_ARRAY_SIZE for d in shape):
        raise PacketError(f"array '{name}' has a dimension out of range", "bad_array")
    size = math.prod(shape)
    if size > MAX_ARRAY_SIZE:
        raise PacketError(f"array '{name}' has {size} elements (max {MAX_ARRAY_SIZE})", "bad_array")
    if not isinstance(data, bytes):
        raise PacketError(f"array '{name}' data is not bytes", "bad_array")
    if len(data) != 8 * size:
        raise PacketError(
            f"array '{name}' has {len(data)} data bytes, shape needs {8 * size}", "bad_array"
        )
    return _freeze_array(name, np.frombuffer(data, dtype=_F64).reshape(shape))


def _shape_matches(shape: tuple[int, ...], want: Shape) -> bool:
    """Same rank, every fixed length equal, every free (None) length >= 1: no empty arrays."""
    return len(shape) == len(want) and all(d >= 1 and (w is None or w == d) for d, w in zip(shape, want))


def decode(
    raw: bytes,
    *,
    run_id: str,
    edge: str | None = None,
    k_now: int | None = None,
    max_future_steps: int = 1,
    max_past_steps: int | None = 0,
    expected: dict[str, Shape] | None = None,
    max_bytes: int = 1 << 20,
    ring: KeyRing | None = None,
) -> DataPacket:
    """Validate and decode a data packet; raise ``PacketError`` (and only that) if bad.

    - ``ring``: if given, the packet must be authenticated: its MAC is verified first, under
      the key of a role allowed to send on ``edge`` (required then), before anything is
      parsed; then version 2, the run's nonce and the sender are checked (code ``forged``).
    - ``edge``: if given, the packet must be stamped for this edge.
    - ``k_now``: if given, require ``k_now - max_past_steps <= k <= k_now + max_future_steps``
      (``max_past_steps=None`` disables the lower bound).
    - ``expected``: array name -> shape (``None`` = any size on that axis); the
      packet must carry exactly these arrays, each dimension of length >= 1.
    - ``raw`` may also be a ``zenoh.ZBytes`` (anything with ``to_bytes()``).
    """
    if ring is not None:
        if edge is None:
            raise ValueError("an authenticated decode needs the edge (it names the allowed senders)")
        body, signer = _authenticate(raw, ring, ring.senders_of(edge), edge, max_bytes)
        obj = _unpack_map(body, max_bytes)
        _check_auth_header(obj, ring, signer)
        _check_envelope(obj, _AUTH_FIELDS, run_id, AUTH_SCHEMA_VERSION)
    else:
        obj = _unpack_map(raw, max_bytes)
        _check_envelope(obj, _FIELDS, run_id)
    return _data_packet(obj, run_id, edge, k_now, max_future_steps, max_past_steps, expected)


def _data_packet(obj: dict[str, Any], run_id: str, edge: str | None, k_now: int | None, max_future_steps: int,
                 max_past_steps: int | None, expected: dict[str, Shape] | None) -> DataPacket:
    """The packet of an envelope-checked map (every field but the envelope validated here)."""
    sender = _wrap(_keys.validate_role, obj["from"], "sender")
    got_edge = _wrap(_keys.validate_edge, obj["edge"], "edge")
    if edge is not None and got_edge != edge:
        raise PacketError(f"edge mismatch (got {got_edge}, expected {edge})", "edge_mismatch")
    k = _check_step(obj["k"])
    t_gen = _check_t_gen(obj["t_gen"])

    arrays_obj = obj["arrays"]
    if not isinstance(arrays_obj, dict):
        raise PacketError("arrays is not a map", "bad_array")
    if len(arrays_obj) > MAX_ARRAYS:
        raise PacketError(f"{len(arrays_obj)} arrays (max {MAX_ARRAYS})", "bad_array")
    arrays = {_check_name(n, "array"): _decode_array(n, s) for n, s in arrays_obj.items()}
    if expected is not None:
        for name in expected:
            if name not in arrays:
                raise PacketError(f"missing array '{name}'", "missing_array")
        for name, arr in arrays.items():
            if name not in expected:
                raise PacketError(f"unexpected array '{name}'", "unexpected_array")
            want = tuple(expected[name])
            if not _shape_matches(arr.shape, want):
                raise PacketError(
                    f"array '{name}' has shape {tuple(arr.shape)}, expected {want}", "shape_mismatch"
                )
    meta = _check_meta(obj["meta"])
    # The step window comes last: "past_step" (a deadline miss or a stale duplicate, as the
    # receiver's runtime tells them apart) then means a packet valid in every other respect.
    if k_now is not None:
        if max_past_steps is not None and k < k_now - max_past_steps:
            raise PacketError(f"step {k} is in the past (now {k_now})", "past_step")
        if k > k_now + max_future_steps:
            raise PacketError(f"step {k} is too far in the future (now {k_now})", "future_step")
    return DataPacket(run_id, sender, got_edge, k, t_gen, arrays, meta)


def peek(raw: object, *, run_id: str, edge: str, authenticated: bool, nonce: bytes | None = None,
         max_bytes: int = 1 << 20) -> DataPacket:
    """Read a data packet WITHOUT verifying its MAC (the attacker proxy's header read).

    The proxy stands for the network and holds no key: it strips the tag of an
    authenticated packet and decodes the rest for its edge and step; the receiver verifies.

    Parameters
    ----------
    raw : bytes
        The packet as published on the tx key.
    run_id, edge : str
        The run and the edge of the tx key.
    authenticated : bool
        The run signs its packets (strip the tag, expect version 2).
    nonce : bytes, optional
        The run's nonce: a packet carrying another one is dropped (code ``wrong_nonce``).

    Returns
    -------
    DataPacket
        The unverified packet.
    """
    if not authenticated:
        return decode(_as_bytes(raw, max_bytes), run_id=run_id, edge=edge, max_past_steps=None, max_bytes=max_bytes)
    data = _as_bytes(raw, max_bytes)
    if len(data) <= TAG_SIZE:
        raise PacketError(f"no room for a {TAG_SIZE}-byte MAC ({len(data)} bytes)", "no_mac")
    obj = _unpack_map(data[:-TAG_SIZE], max_bytes)
    _check_envelope(obj, _AUTH_FIELDS, run_id, AUTH_SCHEMA_VERSION)
    if nonce is not None and obj["nonce"] != nonce:
        raise PacketError("nonce of another run", "wrong_nonce")
    return _data_packet(obj, run_id, edge, None, 0, None, None)


# -- control plane ----------------------------------------------------------


#: Where in a control body a value sits: "body", or (its container's place, its key or index).
#: Spelled out (`_place`) only for an error message: a report's every value is checked.
Place = str | tuple["Place", str | int]


def _place(where: Place) -> str:
    """``body.control.u0``, ``body.edges[2]``: the place of a value, as an error names it."""
    if isinstance(where, str):
        return where
    parent, key = where
    return f"{_place(parent)}[{key}]" if isinstance(key, int) else f"{_place(parent)}.{_short(key, 20)}"


def _check_plain(value: object, depth: int, budget: list[int], where: Place) -> None:
    """Plain msgpack value: None/bool/int/float(finite)/str/bytes/list/str-keyed map."""
    budget[0] -= 1
    if budget[0] < 0:
        raise PacketError(f"control body has too many items (max {MAX_CONTROL_ITEMS})", "bad_body")
    if depth > MAX_CONTROL_DEPTH:
        raise PacketError(f"control body nested too deep at {_place(where)}", "bad_body")
    if value is None or isinstance(value, (bool, str, bytes)):
        return
    if is_int(value):
        if not -(2**63) <= value < 2**64:
            raise PacketError(f"integer out of range at {_place(where)}", "bad_body")
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise PacketError(f"non-finite value at {_place(where)}", "non_finite")
        return
    if isinstance(value, (list, tuple)):
        for idx, item in enumerate(value):
            _check_plain(item, depth + 1, budget, (where, idx))
        return
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise PacketError(f"non-str key {_short(key)} at {_place(where)}", "bad_body")
            _check_plain(item, depth + 1, budget, (where, key))
        return
    raise PacketError(f"unsupported type {type(value).__name__} at {_place(where)}", "bad_body")


_INT_MIN, _INT_END = -(2**63), 2**64


def _is_plain(body: dict[str, Any]) -> bool:
    """True only if `_check_plain` would accept ``body``: one pass over it, level by level.

    The common case of every control message (built-in types, finite floats) is settled here
    without the place bookkeeping `_check_plain` keeps for its errors; anything else, a value
    it would reject or merely an unusual type (a subclass), returns False and `_check_plain`
    decides and names the fault.
    """
    level: list[Any] = [body]
    depth = count = 0
    while level:
        count += len(level)
        if depth > MAX_CONTROL_DEPTH or count > MAX_CONTROL_ITEMS:
            return False
        below: list[Any] = []
        for value in level:
            kind = type(value)
            if kind is float:
                if value - value != 0.0:  # inf - inf and nan - nan are nan
                    return False
            elif kind is int:
                if not _INT_MIN <= value < _INT_END:
                    return False
            elif kind is dict:
                for key in value:
                    if type(key) is not str:
                        return False
                below.extend(value.values())
            elif kind is list or kind is tuple:
                below.extend(value)
            elif not (kind is str or kind is bool or kind is bytes or value is None):
                return False
        level = below
        depth += 1
    return True


def _check_body(body: dict[str, Any]) -> None:
    """Raise ``PacketError`` unless ``body`` is plain (`_check_plain`), at the cost of `_is_plain`."""
    if not _is_plain(body):
        _check_plain(body, 0, [MAX_CONTROL_ITEMS], "body")


def _check_kind(kind: object) -> str:
    if not isinstance(kind, str) or not _NAME_RE.fullmatch(kind):
        raise PacketError(f"invalid control kind {_short(kind)}", "bad_kind")
    return kind


def encode_control(kind: str, body: dict[str, Any], run_id: str, ring: KeyRing | None = None) -> bytes:
    """msgpack bytes of a control message; raises ``PacketError`` on a non-plain body.

    With ``ring`` the message is signed by the ring's role (schema version 2, MAC appended).
    """
    _wrap(_keys.validate_run_id, run_id, "run id")
    _check_kind(kind)
    if not isinstance(body, dict):
        raise PacketError("control body is not a map", "bad_body")
    _check_body(body)
    if ring is None:
        msg = {"v": SCHEMA_VERSION, "run": run_id, "kind": kind, "body": body}
        return msgpack.packb(msg, use_bin_type=True)
    _check_signer(ring, ring.role, run_id)
    msg = {"v": AUTH_SCHEMA_VERSION, "run": run_id, "nonce": ring.nonce, "from": ring.role, "kind": kind,
           "body": body}
    return ring.sign(msgpack.packb(msg, use_bin_type=True))


def decode_control(
    raw: bytes, run_id: str, *, max_bytes: int = 1 << 20, ring: KeyRing | None = None,
    sender: str | None = None,
) -> tuple[str, dict[str, Any]]:
    """Validate and decode a control message to ``(kind, body)``; raise only ``PacketError``.

    With ``ring`` the message must be signed by ``sender`` (the role the key names: the
    orchestrator for the clock and the scenario, the role of a status or mode key); the
    MAC is verified before anything is parsed (code ``forged``).
    """
    if ring is not None:
        if sender is None:
            raise ValueError("an authenticated control decode needs the expected sender")
        body_raw, signer = _authenticate(raw, ring, (sender,), f"control message of {sender}", max_bytes)
        obj = _unpack_map(body_raw, max_bytes)
        _check_auth_header(obj, ring, signer)
        _check_envelope(obj, _AUTH_CONTROL_FIELDS, run_id, AUTH_SCHEMA_VERSION)
    else:
        obj = _unpack_map(raw, max_bytes)
        _check_envelope(obj, _CONTROL_FIELDS, run_id)
    kind = _check_kind(obj["kind"])
    body = obj["body"]
    if not isinstance(body, dict):
        raise PacketError("control body is not a map", "bad_body")
    _check_body(body)
    return kind, body


#: Control messages one status payload may carry (`encode_status_batch`).
MAX_STATUS_BATCH = 256

# msgpack's array headers: fixarray 0x90-0x9f, array 16, array 32. A control message (signed or
# not) starts with a map header, so the first byte tells a batch from a single message.
_ARRAY_HEADERS = frozenset(range(0x90, 0xA0)) | {0xDC, 0xDD}


def encode_status_batch(messages: list[bytes]) -> bytes:
    """One status payload of a role's control messages, in order: the message itself if it
    is one, else a msgpack array of them (each still signed on its own: the batch is framing,
    not a message)."""
    if not 1 <= len(messages) <= MAX_STATUS_BATCH:
        raise ValueError(f"a status batch holds 1..{MAX_STATUS_BATCH} messages, got {len(messages)}")
    if len(messages) == 1:
        return messages[0]
    return msgpack.packb(messages, use_bin_type=True)


def split_status_batch(raw: bytes, max_bytes: int = 1 << 20) -> list[bytes]:
    """The control messages of one status payload (`encode_status_batch`), in order; raise
    only ``PacketError`` (code ``bad_batch``) on a batch that is not an array of at most
    `MAX_STATUS_BATCH` byte strings. Each message is then decoded, and verified, on its own."""
    raw = _as_bytes(raw, max_bytes)
    if not raw or raw[0] not in _ARRAY_HEADERS:
        return [raw]
    try:
        items = msgpack.unpackb(raw, raw=False, use_list=True, max_array_len=MAX_STATUS_BATCH,
                                max_map_len=0, max_str_len=0, max_ext_len=0)
    except Exception as exc:  # msgpack raises a zoo of types; all mean "garbage"
        raise PacketError(f"status batch is not a msgpack array of at most {MAX_STATUS_BATCH} byte strings "
                          f"({type(exc).__name__})", "bad_batch") from None
    if not isinstance(items, list) or not items or not all(isinstance(item, bytes) for item in items):
        raise PacketError("status batch is not a non-empty array of byte strings", "bad_batch")
    return items


# -- drop accounting ----------------------------------------------------------


class DropCounter:
    """Counts dropped packets by reason code and edge; logs them rate-limited.

    Each drop is one WARNING line ``dropped packet on <edge>: <reason>``; per
    reason code only the first ``first_n`` are logged, then every
    ``every_m``-th, so a flood cannot spam the log. Thread-safe (Zenoh
    callbacks run on Zenoh's threads).
    """

    def __init__(
        self, *, first_n: int = 10, every_m: int = 100, logger: logging.Logger | None = None
    ) -> None:
        if first_n < 0 or every_m < 1:
            raise ValueError("need first_n >= 0 and every_m >= 1")
        self._first_n = first_n
        self._every_m = every_m
        self._log = logger if logger is not None else logging.getLogger("rrmpc.wire")
        self._lock = threading.Lock()
        self._by_reason: dict[str, int] = {}
        self._by_edge: dict[str, int] = {}
        self._by_edge_reason: dict[str, dict[str, int]] = {}
        self._total = 0

    def drop(self, edge: str, reason: PacketError | str, *, code: str | None = None) -> None:
        """Record one dropped packet; ``code`` defaults to the error's code (or the str)."""
        if isinstance(reason, PacketError):
            text, key = reason.reason, code or reason.code
        else:
            text, key = str(reason), code or str(reason)
        with self._lock:
            self._total += 1
            n = self._by_reason.get(key, 0) + 1
            self._by_reason[key] = n
            self._by_edge[edge] = self._by_edge.get(edge, 0) + 1
            per = self._by_edge_reason.setdefault(edge, {})
            per[key] = per.get(key, 0) + 1
        if n <= self._first_n:
            self._log.warning("dropped packet on %s: %s", edge, text)
        elif (n - self._first_n) % self._every_m == 0:
            self._log.warning("dropped packet on %s: %s (%d drops of kind %s)", edge, text, n, key)

    @property
    def total(self) -> int:
        with self._lock:
            return self._total

    def count(self, *, edge: str | None = None, reason: str | None = None) -> int:
        """Drops on ``edge`` and/or with reason code ``reason`` (both None: all)."""
        with self._lock:
            if edge is None and reason is None:
                return self._total
            if edge is None:
                return self._by_reason.get(reason, 0)  # type: ignore[arg-type]
            if reason is None:
                return self._by_edge.get(edge, 0)
            return self._by_edge_reason.get(edge, {}).get(reason, 0)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready snapshot: ``{"total", "by_reason", "by_edge", "by_edge_reason"}``."""
        with self._lock:
            return {
                "total": self._total,
                "by_reason": dict(sorted(self._by_reason.items())),
                "by_edge": dict(sorted(self._by_edge.items())),
                "by_edge_reason": {
                    e: dict(sorted(r.items())) for e, r in sorted(self._by_edge_reason.items())
                },
            }


def peek_step(raw: object, tagged: bool = False) -> int | None:
    """The step ``k`` a data packet's header claims, or None if unreadable.

    For a receiver's "drop" status only (its verdict on (edge, k) for the lockstep
    barrier): the value is not verified (no MAC check) and must not be trusted otherwise.

    Parameters
    ----------
    raw : object
        The packet as received.
    tagged : bool
        The packet ends with a MAC tag (an authenticated run).

    Returns
    -------
    int or None
        The claimed step.
    """
    if tagged and isinstance(raw, bytes | bytearray) and len(raw) > TAG_SIZE:
        raw = bytes(raw[:-TAG_SIZE])
    try:
        obj = _unpack_map(raw, 1 << 20)
    except PacketError:
        return None
    k = obj.get("k")
    return k if is_int(k) and 0 <= k <= MAX_STEP else None


def warm_up() -> None:
    """Sign, verify, encode and decode one data packet and one control message, then forget them.

    A process's first packet pays once for what every later one reuses (OpenSSL's first
    digest of the process, msgpack's and NumPy's first calls, and in a forked role the first
    touch of every page of that code): 1.5 ms to encode and sign the first measurement in a
    freshly forked process, 0.03-0.06 ms for the next ones. Every role calls it before it
    reports ready, so none pays it on the clock. Stateless: no packet, key or counter outlives
    the call.
    """
    run, sender, receiver, edge = "warm-up", "plant", "controller/veh/1", "veh/1/sc"
    rings = generate_keyrings(run, [sender, receiver], {edge: [receiver]})
    packet = DataPacket(run_id=run, sender=sender, edge=edge, k=0, t_gen=0.0, arrays={"x": np.zeros(2)}, meta={})
    decode(encode(packet, rings[sender]), run_id=run, edge=edge, k_now=0, ring=rings[receiver],
           expected={"x": (2,)})
    decode_control(encode_control("phase_done", {"k": 0, "phase": "sense", "sent": {edge: True}}, run, rings[sender]),
                   run, ring=rings[receiver], sender=sender)
