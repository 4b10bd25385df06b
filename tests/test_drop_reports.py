"""A role's drop reports under a flood (`DropReports`), and the orchestrator's bounded drop log."""

from __future__ import annotations

from rrmpc.orchestrator.conductor import DROP_LOG_EVERY, DROP_LOG_FIRST, Conductor
from rrmpc.wire.runtime import DROP_REPORT_BATCH, DROP_REPORT_FIRST, VERDICT_WINDOW_STEPS, DropReports


def test_a_flood_without_steps_is_reported_one_by_one_then_in_batches() -> None:
    r = DropReports()
    reports = [r.decide("auv/ca", "not_msgpack", n, None) for n in range(1, DROP_REPORT_FIRST + 3 * DROP_REPORT_BATCH + 8)]
    sent = [x for x in reports if x is not None]
    assert sent[:DROP_REPORT_FIRST] == [(1, None)] * DROP_REPORT_FIRST
    assert sent[DROP_REPORT_FIRST:] == [(DROP_REPORT_BATCH, None)] * 3
    # What the orchestrator counts lags the role's count by fewer than one batch.
    assert len(reports) - sum(n for n, _ in sent) == 7
    # Another code on the same channel has its own allowance.
    assert r.decide("auv/ca", "forged", 1, None) == (1, None)


def test_a_verdict_is_reported_at_once_once_per_step_near_the_receivers_step() -> None:
    r = DropReports(first=0)
    assert r.decide("auv/ca", "forged", 1, 12, k_now=12) == (1, 12)
    assert r.decide("auv/ca", "forged", 2, 12, k_now=12) is None  # the verdict on (auv/ca, 12) is known
    assert r.decide("auv/sc", "forged", 1, 12, k_now=12) == (1, 12)  # another channel
    assert r.decide("auv/ca", "stale", 1, 9, k_now=12) == (1, 9)  # a replayed older step
    # A step far from the receiver's (an injected packet may name any) is no verdict: batched.
    assert r.decide("auv/ca", "forged", 3, 10**9, k_now=12) is None
    assert r.decide("auv/ca", "forged", 4, 12 - VERDICT_WINDOW_STEPS - 1, k_now=12) is None
    assert r.decide("plant", "bad_array", 1, 5) == (1, 5)  # no receiver step known: any step is a verdict


class _Events:
    def __init__(self) -> None:
        self.lines: list[dict] = []

    def write(self, kind: str, **fields) -> None:
        self.lines.append({"event": kind, **fields})


def test_the_orchestrator_counts_batches_and_logs_a_bounded_sample() -> None:
    c = Conductor.__new__(Conductor)  # only the drop bookkeeping, no bus
    c.drop_counts, c.events = {}, _Events()
    for _ in range(DROP_LOG_FIRST + 5):
        c._log_drop(("plant", "auv/ca", "forged"), 1, role="plant", edge="auv/ca", reason="MAC", code="forged")
    for _ in range(30):
        c._log_drop(("plant", "auv/ca", "forged"), DROP_REPORT_BATCH, role="plant", edge="auv/ca", reason="MAC",
                    code="forged")
    total = DROP_LOG_FIRST + 5 + 30 * DROP_REPORT_BATCH
    assert c.dropped == total and c.drops_by_code() == {"forged": total}
    assert c.drops_by_role() == {"plant": {"forged": total}}
    counted = [e["count"] for e in c.events.lines if "count" in e]
    assert len(c.events.lines) == DROP_LOG_FIRST + total // DROP_LOG_EVERY
    assert counted == sorted(counted) and counted[-1] <= total
