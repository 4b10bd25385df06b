"""The fleet's dual-mode condition (3.12): flags in the step reports, the conjunction on the clock."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from runs import rrmpc

from rrmpc.orchestrator.dual_mode import REALTIME_FLAG_LAG_STEPS, DualModeFlags
from rrmpc.orchestrator.status import check_status
from rrmpc.wire.errors import PacketError

ROLES = ("controller/veh/1", "controller/veh/2", "controller/veh/3")


def test_lockstep_the_condition_is_every_flag_of_the_step() -> None:
    f = DualModeFlags(ROLES)
    f.heard(ROLES[0], 4, True)
    f.heard(ROLES[1], 4, True)
    assert not f.all_in(4, 0)  # vehicle 3 has not said
    f.heard(ROLES[2], 4, True)
    assert f.all_in(4, 0)
    assert not f.all_in(5, 0)  # the flags of step 4 say nothing of step 5
    f.heard(ROLES[1], 5, False)
    assert not f.all_in(5, 0)


def test_realtime_a_flag_counts_while_it_is_recent_and_a_silent_vehicle_is_outside() -> None:
    f = DualModeFlags(ROLES)
    assert not f.all_in(0, REALTIME_FLAG_LAG_STEPS)  # nobody heard: outside
    for r in ROLES:
        f.heard(r, 10, True)
    assert f.all_in(10 + REALTIME_FLAG_LAG_STEPS, REALTIME_FLAG_LAG_STEPS)
    assert not f.all_in(11 + REALTIME_FLAG_LAG_STEPS, REALTIME_FLAG_LAG_STEPS)  # vehicle reports stopped coming
    f.heard(ROLES[0], 12, False)
    assert not f.all_in(12, REALTIME_FLAG_LAG_STEPS)  # one left its region


def test_an_older_or_unknown_flag_never_overwrites() -> None:
    f = DualModeFlags(ROLES)
    for r in ROLES:
        f.heard(r, 5, True)
    f.heard(ROLES[0], 4, False)  # a late report
    f.heard("controller/veh/9", 6, False)  # not a flag role
    assert f.newest[ROLES[0]] == (5, True) and set(f.newest) == set(ROLES) and f.all_in(5, 0)


def test_a_report_s_flag_must_be_a_bool() -> None:
    good = {"k": 0, "phase": "mode", "sent": {}, "in_terminal": True}
    check_status("phase_done", good, lambda phase, body: None)
    for bad in (1, None, "true", [True]):
        with pytest.raises(PacketError, match="in_terminal"):
            check_status("phase_done", {**good, "in_terminal": bad}, lambda phase, body: None)


@pytest.mark.alone  # times real-time deadlines: `make test` runs it by itself
@pytest.mark.process
def test_a_realtime_fleet_enters_dual_mode_on_the_clock_s_condition(tmp_path: Path) -> None:
    """fleet-thesis `proposed` enters dual mode at k = 11 in lockstep; in realtime, where each
    vehicle solves on the others' flags of a step or two before, it still does, and stays
    (only the bookkeeping of timing is left unasserted: it depends on the load)."""
    out = tmp_path / "rt"
    res = rrmpc("run", "fleet-thesis", "--steps", "30", "--clock", "realtime", "--out", str(out), "--quiet",
                "--no-figures")
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["clock"] == "realtime"
    assert m["dual_mode_step"] is not None and 11 <= m["dual_mode_step"] <= 20, m["dual_mode_step"]
    assert m["feedback_steps"] >= 30 - 20 - 1, m["feedback_steps"]
