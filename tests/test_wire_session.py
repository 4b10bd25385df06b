"""Zenoh session config, and one in-process router + two clients carrying a DataPacket."""

from __future__ import annotations

import argparse
import json
import queue
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from rrmpc.wire.errors import ConfigError
from rrmpc.wire.keys import Keys, neighbour_edge
from rrmpc.wire.packets import DataPacket, decode, encode
from rrmpc.wire.session import (
    add_zenoh_args,
    free_tcp_endpoint,
    open_session,
    zenoh_config,
    zenoh_config_from_args,
)


def _get(conf: zenoh.Config, path: str) -> object:
    return json.loads(conf.get_json(path))


@pytest.fixture(autouse=True)
def _no_env_config(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)


def test_defaults_disable_multicast() -> None:
    conf = zenoh_config()
    assert _get(conf, "scouting/multicast/enabled") is False


def test_defaults_disable_shared_memory_unless_the_file_sets_it(tmp_path: Path) -> None:
    assert _get(zenoh_config(), "transport/shared_memory/enabled") is False
    path = tmp_path / "z.json5"
    path.write_text("{ transport: { shared_memory: { enabled: true } } }")
    assert _get(zenoh_config(config_file=path), "transport/shared_memory/enabled") is True


def test_mode_connect_listen() -> None:
    conf = zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"],
                        listen=["tcp/127.0.0.1:0"])
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]


def test_args_round_trip() -> None:
    parser = argparse.ArgumentParser()
    add_zenoh_args(parser)
    args = parser.parse_args(["--mode", "router", "--listen", "tcp/127.0.0.1:7000",
                              "--connect", "tcp/127.0.0.1:7001", "--connect", "tcp/127.0.0.1:7002"])
    conf = zenoh_config_from_args(args)
    assert _get(conf, "mode") == "router"
    assert _get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7000"]
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7001", "tcp/127.0.0.1:7002"]
    assert _get(conf, "scouting/multicast/enabled") is False
    with pytest.raises(SystemExit):
        parser.parse_args(["--mode", "bogus"])


def test_config_file_and_overrides(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:9000"] } }')
    conf = zenoh_config(config_file=path)
    assert _get(conf, "mode") == "client"
    assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:9000"]
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(zenoh_config(mode="peer", config_file=path), "mode") == "peer"


def test_config_file_may_enable_multicast(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text("{ scouting: { multicast: { enabled: true } } }")
    assert _get(zenoh_config(config_file=path), "scouting/multicast/enabled") is True


def test_env_var_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "router" }')
    monkeypatch.setenv("ZENOH_CONFIG", str(path))
    assert _get(zenoh_config(), "mode") == "router"
    monkeypatch.setenv("ZENOH_CONFIG", str(tmp_path / "missing.json5"))
    with pytest.raises(ConfigError):
        zenoh_config()


@pytest.mark.parametrize("content", ["{ mode: ", '{ mode: "bogus" }', "[1, 2]"])
def test_invalid_config_file(tmp_path: Path, content: str) -> None:
    path = tmp_path / "bad.json5"
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        zenoh_config(config_file=path)
    assert "\n" not in str(info.value)


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        zenoh_config(config_file=tmp_path / "nope.json5")
    assert "nope.json5" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    "kwargs",
    [{"mode": "bogus"}, {"connect": ["garbage"]}, {"listen": ["nope"]}, {"connect": "tcp/1.2.3.4:5"}],
)
def test_invalid_settings(kwargs: dict[str, object]) -> None:
    with pytest.raises(ConfigError) as info:
        zenoh_config(**kwargs)  # type: ignore[arg-type]
    msg = str(info.value)
    assert "\n" not in msg and ".rs:" not in msg


def test_free_tcp_endpoint() -> None:
    ep = free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:")
    assert 0 < int(ep.rsplit(":", 1)[1]) < 65536


def test_router_and_two_clients_carry_a_packet() -> None:
    endpoint = free_tcp_endpoint()
    keys = Keys("test_wire_session")
    edge = neighbour_edge(2, 1)
    sent = DataPacket(
        run_id=keys.run_id, sender="controller/veh/2", edge=edge, k=4, t_gen=1.2,
        arrays={"u_seq": np.linspace(-1.0, 1.0, 12).reshape(6, 2)}, meta={"mode": "dual"},
    )
    received: queue.Queue[tuple[str, bytes]] = queue.Queue()

    confs = [zenoh_config(mode="router", listen=[endpoint])]
    confs += [zenoh_config(mode="client", connect=[endpoint]) for _ in range(2)]
    assert all(_get(c, "scouting/multicast/enabled") is False for c in confs)

    with (
        open_session(confs[0]),
        open_session(confs[1]) as sub_session,
        open_session(confs[2]) as pub_session,
    ):
        subscriber = sub_session.declare_subscriber(
            keys.tx_all(), lambda s: received.put((str(s.key_expr), s.payload.to_bytes()))
        )
        publisher = pub_session.declare_publisher(keys.tx(edge))
        # Subscriptions propagate asynchronously: publish until one arrives.
        deadline = time.monotonic() + 5.0
        got = None
        while got is None and time.monotonic() < deadline:
            publisher.put(encode(sent))
            try:
                got = received.get(timeout=0.1)
            except queue.Empty:
                pass
        publisher.undeclare()
        subscriber.undeclare()

    assert got is not None, "no packet arrived within 5 s"
    key, payload = got
    assert keys.edge_from_tx_key(key) == edge
    assert decode(payload, run_id=keys.run_id, edge=edge, k_now=4) == sent


def test_open_session_port_in_use_is_a_config_error() -> None:
    endpoint = free_tcp_endpoint()
    with open_session(zenoh_config(mode="router", listen=[endpoint])):
        with pytest.raises(ConfigError) as info:
            open_session(zenoh_config(mode="router", listen=[endpoint]))
        assert "\n" not in str(info.value)
