"""The fleet's dual-mode condition (3.12) as the orchestrator knows it, for the clock's ticks.

Dual mode (3.13) needs every agent to know whether every agent is in its terminal region
Omega(eps_i): the "detection mechanism" section 3.3.3 assumes, on the control plane, never
attacked. Each vehicle controller says its own flag in its step report to the orchestrator
(lockstep: the "mode" phase's; realtime: the "control" phase's), and every clock tick of a
fleet run carries the conjunction, ``all_in_terminal``. That is m reports and one tick a
step, where a flag from every vehicle to every other was m(m-1) deliveries, each a MAC
check at its receiver (16 256 a step at m = 128).

lockstep  the control tick of step k comes after every vehicle reported its flag of step k
          (the mode phase is a barrier): the conjunction is exact, as when every vehicle
          heard every other's flag of step k.
realtime  a tick carries the conjunction of every vehicle's newest flag, each of step
          k - `REALTIME_FLAG_LAG_STEPS` or later (a vehicle whose flag is older, or never
          came, counts as outside its region, which keeps every agent on P_i). A tick is
          built when the one before it is sent (`rrmpc.orchestrator.realtime.Metronome`):
          the sense tick of step k at step k-1's actuation tick, when the reports of step
          k-1 are coming in. So a realtime vehicle solves step k on its own flag of step k
          and the others' of step k-1 or k-2: it enters dual mode one or two steps later
          than in lockstep.
"""

from __future__ import annotations

from collections.abc import Iterable

#: Realtime: how many steps older than the tick a vehicle's newest flag may be and still count.
REALTIME_FLAG_LAG_STEPS = 2


class DualModeFlags:
    """Every flag role's newest dual-mode flag (3.12), from the step reports.

    Parameters
    ----------
    roles : iterable of str
        The roles whose reports carry ``in_terminal`` (the vehicle controllers).

    The table's keys are fixed at construction and only its values change, so the realtime
    clock's thread may read it (`all_in`) while the orchestrator's thread writes it (`heard`).
    """

    def __init__(self, roles: Iterable[str]) -> None:
        self.newest: dict[str, tuple[int, bool]] = {r: (-1, False) for r in roles}

    def heard(self, role: str, k: int, flag: bool) -> None:
        """``role``'s flag of step k; one older than its newest (a late report) is ignored."""
        if role in self.newest and k > self.newest[role][0]:
            self.newest[role] = (k, flag)

    def all_in(self, k: int, lag: int) -> bool:
        """(3.12) at step k: every role's newest flag is set and of step k - ``lag`` or later."""
        return all(flag and kf >= k - lag for kf, flag in list(self.newest.values()))
