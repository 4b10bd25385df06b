"""Zenoh session configuration shared by every role process.

Follows zenoh-python's ``examples/common/common.py``: one helper adds
``--mode/--connect/--listen/--zenoh-config`` to a parser, one turns the parsed
arguments into a ``zenoh.Config``. Unlike Zenoh's default, multicast scouting
is OFF unless the config file sets it, so two runs on one host never discover
each other; processes of a run find each other through explicit endpoints
(typically the orchestrator's router, see ``free_tcp_endpoint``). Zenoh's shared-memory
transport is OFF too unless the file mentions ``shared_memory``: every payload of a run is
far below its 3 kB threshold, so it carried nothing, yet each process touched its 16 MB pool
(measured: a 16-vehicle fleet's vehicle process 105 MB resident with it, 85 MB without).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
from collections.abc import Sequence
from pathlib import Path

import zenoh

from rrmpc.wire.errors import ZenohConfigError

__all__ = [
    "MODES",
    "CONFIG_ENV",
    "add_zenoh_args",
    "zenoh_config_from_args",
    "zenoh_config",
    "open_session",
    "free_tcp_endpoint",
]

MODES = ("peer", "client", "router")
CONFIG_ENV = "ZENOH_CONFIG"

# zenoh errors end with " at /path/to/file.rs:123." — noise for a one-line reason.
_RUST_LOCATION_RE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


_JSON5_MSG_RE = re.compile(r'Json5Err\(Message \{ msg: "(.*?)", location')


def _one_line(exc: BaseException) -> str:
    text = _RUST_LOCATION_RE.sub("", str(exc)).strip()
    inner = _JSON5_MSG_RE.search(text)
    if inner is not None:
        text = inner.group(1)
    return " ".join(text.split()) or type(exc).__name__


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--mode``, ``--connect`` (repeatable), ``--listen`` (repeatable), ``--zenoh-config``."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=MODES, default=None, help="zenoh session mode (default: peer)")
    group.add_argument(
        "--connect", metavar="ENDPOINT", action="append", default=None,
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen", metavar="ENDPOINT", action="append", default=None,
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--zenoh-config", metavar="FILE", default=None,
        help=f"zenoh json5 config file (default: ${CONFIG_ENV} if set)",
    )


def zenoh_config_from_args(args: argparse.Namespace) -> zenoh.Config:
    """``zenoh_config`` from arguments added by ``add_zenoh_args``."""
    return zenoh_config(
        mode=getattr(args, "mode", None),
        connect=getattr(args, "connect", None) or (),
        listen=getattr(args, "listen", None) or (),
        config_file=getattr(args, "zenoh_config", None),
    )


def _insert(conf: zenoh.Config, path: str, value: object) -> None:
    try:
        conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"invalid zenoh setting {path}={json.dumps(value)}: {_one_line(exc)}") from None


def zenoh_config(
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | os.PathLike[str] | None = None,
) -> zenoh.Config:
    """Build a ``zenoh.Config``; explicit arguments override the file.

    ``config_file=None`` falls back to ``$ZENOH_CONFIG`` when set. ``mode=None``
    keeps the file's mode (Zenoh's default: peer). Multicast scouting is
    disabled unless the file mentions ``multicast``, the shared-memory transport unless it
    mentions ``shared_memory`` (then the file decides).
    Raises ``ZenohConfigError`` on a missing/invalid file, mode or endpoint.
    """
    if config_file is None:
        config_file = os.environ.get(CONFIG_ENV) or None
    file_sets_multicast = False
    file_sets_shared_memory = False
    if config_file is not None:
        path = Path(config_file)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ZenohConfigError(f"cannot read zenoh config {path}: {exc.strerror or exc}") from None
        try:
            conf = zenoh.Config.from_json5(text)
        except zenoh.ZError as exc:
            raise ZenohConfigError(f"invalid zenoh config {path}: {_one_line(exc)}") from None
        # A textual check is enough: the file either says something about multicast or not.
        file_sets_multicast = re.search(r"\bmulticast\b", text) is not None
        file_sets_shared_memory = re.search(r"\bshared_memory\b", text) is not None
    else:
        conf = zenoh.Config()
    if not file_sets_multicast:
        _insert(conf, "scouting/multicast/enabled", False)
    if not file_sets_shared_memory:
        _insert(conf, "transport/shared_memory/enabled", False)
    if mode is not None:
        if mode not in MODES:
            raise ZenohConfigError(f"invalid zenoh mode {mode!r}: expected one of {', '.join(MODES)}")
        _insert(conf, "mode", mode)
    if isinstance(connect, str) or isinstance(listen, str):
        raise ZenohConfigError("connect/listen must be sequences of endpoints, not a single str")
    if connect:
        _insert(conf, "connect/endpoints", list(connect))
    if listen:
        _insert(conf, "listen/endpoints", list(listen))
    return conf


def open_session(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(config)``; use as a context manager so the session is closed on exit.

    Raises ``ZenohConfigError`` (one line) when Zenoh refuses, e.g. a listen port in use.
    """
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise ZenohConfigError(f"cannot open zenoh session: {_one_line(exc)}") from None


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A ``tcp/<host>:<port>`` endpoint on a port that was free a moment ago.

    The port is released before returning, so another process could grab it
    first; good enough for tests and for a router the orchestrator opens at once.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"
