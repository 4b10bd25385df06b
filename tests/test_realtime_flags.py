"""Realtime dual-mode flags (3.12) published on change with a heartbeat (`RealtimeFlags`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from runs import rrmpc

from rrmpc.agents.node import MODE_HEARTBEAT_STEPS, RealtimeFlags

#: Times real-time deadlines, real links or machine-wide state: `make test` runs it by itself.
pytestmark = pytest.mark.alone


def test_an_unchanged_flag_is_published_once_per_heartbeat() -> None:
    f = RealtimeFlags(m=2)
    published = [k for k in range(35) if f.own("controller/veh/1", k, True)]
    assert published == [0, MODE_HEARTBEAT_STEPS, 2 * MODE_HEARTBEAT_STEPS, 3 * MODE_HEARTBEAT_STEPS]


def test_a_change_is_published_at_once_either_way() -> None:
    f = RealtimeFlags(m=2)
    flags = [True, True, False, False, True]
    assert [k for k, flag in enumerate(flags) if f.own("controller/veh/1", k, flag)] == [0, 2, 4]


def test_outside_its_region_a_vehicle_publishes_only_that_it_left() -> None:
    """Unheard counts as outside: no flag before the region is reached, none repeated after leaving."""
    f = RealtimeFlags(m=2)
    flags = [False] * 25 + [True] * 3 + [False] * 30 + [True]
    assert [k for k, flag in enumerate(flags) if f.own("controller/veh/1", k, flag)] == [25, 28, 58]
    g = RealtimeFlags(m=2)  # and the receiver of those flags sees the vehicle outside throughout
    for k, flag in enumerate(flags):
        g.own("controller/veh/2", k, True)
        if f.own("controller/veh/1", k, flag):
            g.heard("controller/veh/1", k, flag)
        assert g.all_in(k) == flag, k


def test_3_12_holds_on_every_vehicles_newest_flag_while_fresh() -> None:
    f = RealtimeFlags(m=3)
    f.own("a", 0, True)
    f.heard("b", 0, True)
    assert not f.all_in(0)  # c unheard
    f.heard("c", 0, True)
    assert f.all_in(0)
    # Nothing new from b and c (unchanged): still set until their flags are a heartbeat and a step old.
    assert f.all_in(MODE_HEARTBEAT_STEPS + 1)
    assert not f.all_in(MODE_HEARTBEAT_STEPS + 2)
    f.heard("b", 12, True)
    f.heard("c", 12, True)
    f.own("a", 12, True)
    assert f.all_in(12)
    f.heard("b", 13, False)  # b left its region
    assert not f.all_in(13)


def test_an_older_flag_never_overwrites_a_newer_one() -> None:
    f = RealtimeFlags(m=2)
    f.own("a", 5, True)
    f.heard("b", 5, False)
    f.heard("b", 4, True)  # overtaken on the way
    assert f.newest["b"] == (5, False) and not f.all_in(5)


@pytest.mark.process
def test_a_realtime_fleet_enters_dual_mode_on_the_heartbeat_flags(tmp_path: Path) -> None:
    """fleet-thesis `proposed` enters dual mode at k = 11 in lockstep; in realtime, on flags
    published only on change (every vehicle's flag is unchanged from then on), it still does,
    and stays (only the bookkeeping of timing is left unasserted: it depends on the load)."""
    out = tmp_path / "rt"
    res = rrmpc("run", "fleet-thesis", "--steps", "30", "--clock", "realtime", "--out", str(out), "--quiet",
                "--no-figures")
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["clock"] == "realtime"
    assert m["dual_mode_step"] is not None and 9 <= m["dual_mode_step"] <= 20, m["dual_mode_step"]
    assert m["feedback_steps"] >= 30 - 20 - 1, m["feedback_steps"]
