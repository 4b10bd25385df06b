"""Byte-level tampering with data packets, as the network (the proxy) can do it: no keys.

The proxy never re-encodes a packet through the codec: it unpacks the msgpack map,
changes the fields it attacks (the arrays' data, or the header's ``k``/``t_gen``) and packs
the map again with every other field, in order, untouched -- including any MAC or nonce a
sender added, which then no longer matches the bytes. Re-signing (a compromised sender
key) is a separate, explicit step (`AttackerCore`'s ``resign`` hook).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import msgpack
import numpy as np

from rrmpc.wire.auth import TAG_SIZE

__all__ = ["unpack", "stamp_of", "rewrite_arrays", "restamp"]

_F64 = np.dtype("<f8")


def split_tag(payload: bytes, tagged: bool) -> tuple[bytes, bytes]:
    """``(body, tag)`` of a packet: an authenticated run's packets end with a MAC tag.

    The proxy has no keys: a body it rewrites keeps the old tag, which then fails at the
    receiver, so the rewrite becomes a loss (unless a compromised key re-signs it).
    """
    if tagged and len(payload) > TAG_SIZE:
        return payload[:-TAG_SIZE], payload[-TAG_SIZE:]
    return payload, b""


def unpack(payload: bytes) -> dict[str, Any]:
    """The packet's outer msgpack map (field order kept); ValueError if it is not one."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises a zoo of types
        raise ValueError(f"not a msgpack packet ({type(exc).__name__})") from None
    if not isinstance(obj, dict):
        raise ValueError("not a msgpack map")
    return obj


def _pack(obj: dict[str, Any]) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def stamp_of(payload: bytes, tagged: bool = False) -> tuple[int, float] | None:
    """``(k, t_gen)`` of a packet's header, or None if unreadable."""
    try:
        obj = unpack(split_tag(payload, tagged)[0])
    except ValueError:
        return None
    k, t = obj.get("k"), obj.get("t_gen")
    if not isinstance(k, int) or isinstance(k, bool) or not isinstance(t, (int, float)) or isinstance(t, bool):
        return None
    return k, float(t)


def rewrite_arrays(payload: bytes, fn: Callable[[str, np.ndarray], np.ndarray | None], tagged: bool = False) -> bytes:
    """The packet with each array ``a`` named ``n`` replaced by ``fn(n, a)`` (None: unchanged).

    Parameters
    ----------
    payload : bytes
        The packet as sent.
    fn : callable
        ``fn(name, array) -> new array of the same shape, or None``.
    tagged : bool
        The packet ends with a MAC tag (kept as it was: it no longer matches).

    Returns
    -------
    bytes
        The rewritten packet; every other field is kept byte for byte in value and order.
    """
    payload, tag = split_tag(payload, tagged)
    obj = unpack(payload)
    arrays = obj.get("arrays")
    if not isinstance(arrays, dict):
        raise ValueError("packet has no arrays map")
    for name, spec in arrays.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("data"), bytes):
            raise ValueError(f"array {name!r} is not a {{shape, data}} map")
        shape = tuple(spec.get("shape", []))
        a = np.frombuffer(spec["data"], dtype=_F64).reshape(shape)
        new = fn(name, a)
        if new is None:
            continue
        new = np.asarray(new, dtype=np.float64)
        if new.shape != a.shape:
            raise ValueError(f"rewritten array {name!r} changed shape {a.shape} -> {new.shape}")
        spec["data"] = new.astype(_F64, copy=False).tobytes()
    return _pack(obj) + tag


def restamp(payload: bytes, k: int, t_gen: float, tagged: bool = False) -> bytes:
    """The packet with its header's step and generation time replaced (a replay claiming freshness)."""
    payload, tag = split_tag(payload, tagged)
    obj = unpack(payload)
    obj["k"], obj["t_gen"] = int(k), float(t_gen)
    return _pack(obj) + tag
