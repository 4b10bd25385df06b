"""DoS schedules: which sampling steps of one edge are jammed.

A schedule is a frozen, validated description of an attack on ONE edge over the
discrete steps ``k = 0 .. steps-1``.  ``schedule.jammed(steps, rng)`` draws a
boolean array; ``True`` at ``k`` means the edge is jammed at step ``k``, i.e. the
attacker proxy drops every packet stamped ``k`` on that edge.  All randomness
comes from the ``rng`` passed in (see ``rrmpc.scenario.attacks.AttackPlan`` for how it is
derived), so a schedule object itself is pure data.

Kinds (the ``kind`` key of an ``[[attack.rules]]`` table):

``intervals``
    ``intervals = [[start, duration], ...]``: steps ``start .. start+duration-1``
    are jammed.  ``start >= 0``, ``duration >= 1``; overlapping or adjacent
    intervals are merged (union).  Parts beyond the run are ignored.
    ``max_duration`` (optional) declares Assumption 3's bound; a merged interval
    longer than it is refused.
``bounded-random`` (thesis Assumption 3)
    Bursts of uniform random length in ``[min_duration, max_duration]``
    (``max_duration`` is T_a, in steps) separated by at least ``min_gap`` clean
    steps (default 1: "the interval between adjacent DoS attacks launching
    time should at least contain one sampling instant").  At each eligible step
    an attack is launched with probability ``rate`` (default 0.05).
``frequency-duration`` (thesis Assumption 7)
    Random bursts such that for EVERY window ``[k0, k1]`` (both inclusive)
    ``sum(jammed[k0..k1]) <= alpha + gamma*(k1-k0)`` (eq. 3.8).  Built
    greedily so the bound holds by construction, then re-checked with
    :func:`satisfies_assumption7`.  ``n_a`` is Remark 3's
    ``N_a = ceil(alpha/(1-gamma))``.  Burst knobs: ``rate`` (default 0.3),
    ``min_duration`` (default 1), ``max_duration`` (default: the longest burst
    the budget allows, ``floor((alpha-gamma)/(1-gamma))``).  At an idle step an
    attack is decided with probability ``rate`` and its length drawn uniformly
    in ``[min_duration, max_duration]``; it is launched at the first step where
    the whole burst fits the (3.8) budget, so bursts keep their drawn length and
    the long-run jammed fraction stays close to gamma.  Consecutive bursts are
    separated by at least one clean step.  Note that ``alpha < 1`` allows
    no jammed step at all (the window ``[k, k]`` gives ``1 <= alpha``).
``bernoulli``
    Each step is jammed independently with probability ``p``.  ``max_duration``
    (optional) declares a bound on its bursts; such a draw is not bounded by
    construction, so a seeded draw with a longer burst is refused (`AttackPlan`).

Declared bounds (``declared_bound``): what a defence may know of the attack model, never the
draw. ``bounded-random``: its ``max_duration`` (Assumption 3's T_a); ``frequency-duration``:
Remark 3's ``N_a = ceil(alpha/(1-gamma))`` (Assumption 7); ``intervals`` and ``bernoulli``:
their ``max_duration`` if declared, else None (the rule declares nothing to size N_a from).
A deception rule's bound is that of its ``when`` schedule.

Common keys of every kind: ``start`` (default 0) and ``stop`` (default: end of
run, exclusive) restrict the attack to steps ``start <= k < stop``.

Step 0 is never jammed, whatever the kind (thesis Remark 2: "when t = 0, we
need to assume that the attacks do not exist" -- the receivers need one
packet before they can compensate).  Random kinds draw inside the window
``[max(start, 1), min(stop, steps))`` only, so the budget is not wasted on
steps that are cleared afterwards.

Use :func:`schedule_from_dict` to build a schedule from a TOML/JSON table; it
rejects unknown keys, wrong types (bools are not numbers) and out-of-range
values with a one-line :class:`ScheduleError` naming the key.

Deception rules (beyond DoS; the thesis's future work, section 4.2)
-------------------------------------------------------------------
A rule whose ``kind`` is a deception kind says WHAT the proxy does to a packet; its
``when`` table (any timing kind above, with its keys) says WHEN::

    [[attack.rules]]
    edges = ["auv/sc"]
    kind = "fdi"
    mode = "bias"
    magnitude = 0.5
    components = [0, 1]
    when = { kind = "intervals", intervals = [[50, 20]] }

``fdi`` (false-data injection)
    The proxy rewrites the packet's arrays (the header is left alone).
    ``mode = "bias"``: ``a' = a + magnitude``; ``"scale"``: ``a' = magnitude * a``;
    ``"random"``: ``a' = a + w``, ``w`` uniform in ``[-magnitude, magnitude]``
    (``magnitude >= 0``), drawn per element from the stream of (seed, rule, edge, k).
    So for bias and random ``max |a' - a| <= |magnitude|``; for scale
    ``|a' - a| = |magnitude - 1| |a|``. ``arrays`` (default: every array of the packet)
    and ``components`` (0-based indices into the last axis, default: all) restrict
    the change.
``replay``
    In place of the fresh packet stamped k the proxy publishes the bytes it recorded
    on that edge for step ``k - delay_steps`` (the newest recorded stamp ``<= k - d``;
    nothing recorded yet: the fresh packet is dropped). ``restamp = true`` rewrites the
    header's ``k`` and ``t_gen`` to the fresh packet's, so the replayed data claims to
    be fresh (a sender's MAC then no longer matches).
``delay``
    The proxy holds the packet stamped k and forwards the original bytes with the
    first packet of that edge stamped ``>= k + delay_steps`` (``delay_steps >= 1``).

``fdi`` and ``replay`` take ``compromised_key`` (default false): the attacker holds
the sender's key and re-signs what it rewrites (only meaningful with packet MACs).
DoS rules are OR-ed as before and win over deception (a dropped packet cannot be
rewritten); among deception rules on one edge and step the later rule wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from rrmpc.wire.checks import is_finite_real, is_integer
from rrmpc.wire.errors import ScheduleError

__all__ = [
    "Schedule",
    "IntervalsSchedule",
    "BoundedRandomSchedule",
    "FrequencyDurationSchedule",
    "BernoulliSchedule",
    "KINDS",
    "DECEPTION_KINDS",
    "FDI_MODES",
    "Deception",
    "FdiAction",
    "ReplayAction",
    "DelayAction",
    "schedule_from_dict",
    "satisfies_assumption7",
    "run_lengths",
    "A7_TOL",
]

#: Absolute tolerance of the (3.8) check (float arithmetic on alpha, gamma).
A7_TOL = 1e-9


# ---------------------------------------------------------------------------
# small validation helpers (messages are one line)


def _show(v: Any) -> str:
    text = repr(v).replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."






def _fail(kind: str, key: str, what: str, v: Any) -> ScheduleError:
    return ScheduleError(f"key '{key}' for kind '{kind}' must be {what}, got {_show(v)}")


def _check_int(kind: str, key: str, v: Any, lo: int) -> int:
    if not is_integer(v) or int(v) < lo:
        raise _fail(kind, key, f"an integer >= {lo}", v)
    return int(v)


def _check_num(kind: str, key: str, v: Any, lo: float, hi: float,
               lo_open: bool = False, hi_open: bool = False) -> float:
    ok = is_finite_real(v)
    if ok:
        x = float(v)
        ok = (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        hi_s = "inf" if math.isinf(hi) else f"{hi:g}"
        raise _fail(kind, key, f"a number in {lb}{lo:g}, {hi_s}{rb}", v)
    return float(v)


def _check_steps(steps: Any) -> int:
    if not is_integer(steps) or int(steps) < 0:
        raise ScheduleError(f"steps must be an integer >= 0, got {_show(steps)}")
    return int(steps)


def run_lengths(jammed: np.ndarray) -> list[tuple[int, int]]:
    """Run-length encoding of the True runs: ``[(start, duration), ...]`` in order."""
    a = np.asarray(jammed, dtype=bool).astype(np.int8)
    if a.size == 0:
        return []
    d = np.diff(np.concatenate(([0], a, [0])))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return [(int(s), int(e - s)) for s, e in zip(starts, ends)]


def satisfies_assumption7(jammed: np.ndarray, alpha: float, gamma: float) -> bool:
    """True iff ``sum(jammed[k0..k1]) <= alpha + gamma*(k1-k0)`` for all ``0 <= k0 <= k1 < n``.

    Exhaustive over all O(n^2) windows but computed in O(n): with the prefix
    sum ``S(k) = sum(jammed[:k])`` the condition is
    ``max_{k1} [S(k1+1) - gamma*k1 + max_{k0<=k1} (gamma*k0 - S(k0))] <= alpha``.
    Tolerance :data:`A7_TOL` (absolute).
    """
    a = np.asarray(jammed, dtype=bool)
    if a.ndim != 1:
        raise ValueError("jammed must be a 1-D array")
    n = a.size
    if n == 0:
        return True
    s = np.concatenate(([0], np.cumsum(a, dtype=np.int64))).astype(np.float64)
    k = np.arange(n, dtype=np.float64)
    end = s[1:] - gamma * k           # S(k1+1) - gamma*k1
    begin = gamma * k - s[:-1]        # gamma*k0 - S(k0)
    worst = end + np.maximum.accumulate(begin)
    return bool(worst.max() <= alpha + A7_TOL)


# ---------------------------------------------------------------------------
# schedules


@dataclass(frozen=True, kw_only=True)
class Schedule:
    """Base class: the step window common to every kind.

    ``start`` (>= 0) and ``stop`` (> start, exclusive; None = end of run) bound
    the steps that may be jammed.  Step 0 is never jammed (Remark 2).
    """

    KIND: ClassVar[str] = ""
    start: int = 0
    stop: int | None = None

    def __post_init__(self) -> None:
        k = self.KIND
        object.__setattr__(self, "start", _check_int(k, "start", self.start, 0))
        if self.stop is not None:
            stop = _check_int(k, "stop", self.stop, 0)
            if stop <= self.start:
                raise _fail(k, "stop", f"an integer > start ({self.start})", self.stop)
            object.__setattr__(self, "stop", stop)

    @property
    def kind(self) -> str:
        return self.KIND

    def window(self, steps: int) -> tuple[int, int]:
        """``(lo, hi)``: steps ``lo <= k < hi`` may be jammed (empty when hi <= lo)."""
        steps = _check_steps(steps)
        lo = max(self.start, 1)  # Remark 2: never at k = 0
        hi = steps if self.stop is None else min(self.stop, steps)
        return lo, max(hi, lo)

    def jammed(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Boolean array of length ``steps``: True = edge jammed at step k."""
        out = np.zeros(_check_steps(steps), dtype=bool)
        lo, hi = self.window(steps)
        if hi > lo:
            out[lo:hi] = self._draw(hi - lo, rng)
        return out

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    @property
    def declared_bound(self) -> int | None:
        """The longest burst the declared model allows (module docstring), None if it declares none."""
        return None

    @property
    def bounded_by_construction(self) -> bool:
        """Every draw respects `declared_bound` (no seeded draw needs checking against it)."""
        return False

    def to_dict(self) -> dict[str, Any]:
        """Fully resolved, JSON/TOML-able table (``schedule_from_dict`` round-trips it)."""
        d: dict[str, Any] = {"kind": self.KIND}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, tuple):
                v = [list(x) if isinstance(x, tuple) else x for x in v]
            d[f.name] = v
        return d


@dataclass(frozen=True, kw_only=True)
class IntervalsSchedule(Schedule):
    """Explicit ``[[start, duration], ...]`` intervals (absolute steps)."""

    KIND: ClassVar[str] = "intervals"
    intervals: tuple[tuple[int, int], ...] = field(default=())
    max_duration: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        k = self.KIND
        if self.max_duration is not None:
            object.__setattr__(self, "max_duration", _check_int(k, "max_duration", self.max_duration, 1))
        if not isinstance(self.intervals, (list, tuple)):
            raise _fail(k, "intervals", "a list of [start, duration] pairs", self.intervals)
        out = []
        for n, iv in enumerate(self.intervals):
            if (not isinstance(iv, (list, tuple)) or len(iv) != 2
                    or not is_integer(iv[0]) or not is_integer(iv[1])):
                raise _fail(k, "intervals", f"a list of [start, duration] integer pairs "
                            f"(entry {n + 1})", iv)
            s, d = int(iv[0]), int(iv[1])
            if s < 0:
                raise _fail(k, "intervals", f"a list of pairs with start >= 0 (entry {n + 1})", iv)
            if d < 1:
                raise _fail(k, "intervals", f"a list of pairs with duration >= 1 (entry {n + 1})",
                            iv)
            out.append((s, d))
        object.__setattr__(self, "intervals", tuple(out))
        if self.max_duration is not None and out:
            full = np.zeros(max(s + d for s, d in out), dtype=bool)
            for s, d in out:
                full[s:s + d] = True
            s0, d0 = max(run_lengths(full), key=lambda r: r[1])
            if d0 > self.max_duration:
                raise _fail(k, "intervals", f"bursts of at most max_duration = {self.max_duration} steps "
                            f"(merged, [{s0}, {d0}] is longer)", self.intervals)

    @property
    def declared_bound(self) -> int | None:
        return self.max_duration

    @property
    def bounded_by_construction(self) -> bool:
        return True  # checked above, seed-free

    def jammed(self, steps: int, rng: np.random.Generator | None = None) -> np.ndarray:
        steps = _check_steps(steps)
        full = np.zeros(steps, dtype=bool)
        for s, d in self.intervals:
            full[s:s + d] = True  # slicing clips at the end of the run
        out = np.zeros(steps, dtype=bool)
        lo, hi = self.window(steps)
        out[lo:hi] = full[lo:hi]
        return out


@dataclass(frozen=True, kw_only=True)
class BoundedRandomSchedule(Schedule):
    """Assumption 3: bursts of at most ``max_duration`` steps, >= ``min_gap`` clean steps apart."""

    KIND: ClassVar[str] = "bounded-random"
    max_duration: int
    min_gap: int = 1
    rate: float = 0.05
    min_duration: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        k = self.KIND
        object.__setattr__(self, "max_duration", _check_int(k, "max_duration", self.max_duration, 1))
        object.__setattr__(self, "min_gap", _check_int(k, "min_gap", self.min_gap, 1))
        object.__setattr__(self, "rate", _check_num(k, "rate", self.rate, 0.0, 1.0))
        md = _check_int(k, "min_duration", self.min_duration, 1)
        if md > self.max_duration:
            raise _fail(k, "min_duration", f"an integer in [1, max_duration={self.max_duration}]",
                        self.min_duration)
        object.__setattr__(self, "min_duration", md)

    @property
    def declared_bound(self) -> int | None:
        """Assumption 3's T_a: ``max_duration``."""
        return self.max_duration

    @property
    def bounded_by_construction(self) -> bool:
        return True

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        out = np.zeros(n, dtype=bool)
        i = 0
        while i < n:
            if rng.random() < self.rate:
                d = int(rng.integers(self.min_duration, self.max_duration + 1))
                out[i:i + d] = True
                i += d + self.min_gap  # the next launch is eligible after min_gap clean steps
            else:
                i += 1
        return out


@dataclass(frozen=True, kw_only=True)
class FrequencyDurationSchedule(Schedule):
    """Assumption 7: ``sum(jammed[k0..k1]) <= alpha + gamma*(k1-k0)`` for every window."""

    KIND: ClassVar[str] = "frequency-duration"
    alpha: float
    gamma: float
    rate: float = 0.3
    min_duration: int = 1
    max_duration: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        k = self.KIND
        object.__setattr__(self, "alpha", _check_num(k, "alpha", self.alpha, 0.0, math.inf))
        object.__setattr__(self, "gamma", _check_num(k, "gamma", self.gamma, 0.0, 1.0,
                                                     lo_open=True, hi_open=True))
        object.__setattr__(self, "rate", _check_num(k, "rate", self.rate, 0.0, 1.0))
        md = _check_int(k, "min_duration", self.min_duration, 1)
        longest = self.longest_burst
        if md > max(longest, 1):
            raise _fail(k, "min_duration",
                        f"<= the longest burst alpha/gamma permit ({longest})", self.min_duration)
        object.__setattr__(self, "min_duration", md)
        if self.max_duration is not None:
            mx = _check_int(k, "max_duration", self.max_duration, 1)
            if mx < md:
                raise _fail(k, "max_duration", f"an integer >= min_duration ({md})",
                            self.max_duration)
            object.__setattr__(self, "max_duration", mx)

    @property
    def n_a(self) -> int:
        """Remark 3: ``N_a = ceil(alpha / (1 - gamma))`` (bound on any attack duration)."""
        return int(math.ceil(self.alpha / (1.0 - self.gamma) - A7_TOL))

    @property
    def declared_bound(self) -> int | None:
        """Remark 3's N_a from the declared alpha, gamma of Assumption 7."""
        return self.n_a

    @property
    def bounded_by_construction(self) -> bool:
        return True  # the draw satisfies (3.8), so every burst is <= longest_burst <= N_a

    @property
    def longest_burst(self) -> int:
        """Longest single burst (3.8) admits: ``d <= alpha + gamma*(d-1)``, i.e. floor((alpha-gamma)/(1-gamma))."""
        if self.alpha + A7_TOL < 1.0:
            return 0
        return max(1, int(math.floor((self.alpha - self.gamma) / (1.0 - self.gamma) + A7_TOL)))

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        out = np.zeros(n, dtype=bool)
        longest = self.longest_burst
        if longest == 0 or self.rate <= 0.0:
            return out
        cap = longest if self.max_duration is None else min(self.max_duration, longest)
        lo_d = min(self.min_duration, cap)
        alpha, gamma, lim = self.alpha, self.gamma, self.alpha + A7_TOL
        # State at step k: s = S(k) (jammed count before k) and m = max_{k0<=k} (gamma*k0 - S(k0)).
        # Windows ending at k1 >= k hold iff S(k1+1) - gamma*k1 + max_{k0<=k1}(...) <= alpha.
        # Jamming k..k+d-1 makes gamma*k0 - S(k0) decrease inside the burst, so the max stays m
        # and the worst window ends at the burst's last step: the burst fits iff
        #     s + d - gamma*(k + d - 1) + m <= alpha.
        # Clean steps never violate (3.8), so the construction is valid by induction.
        s, m = 0, 0.0
        target = 0  # length of the decided, not yet launched burst (0 = idle)
        k = 0
        while k < n:
            m = max(m, gamma * k - s)
            if target == 0 and rng.random() < self.rate:
                target = int(rng.integers(lo_d, cap + 1))
            if target and s + target - gamma * (k + target - 1) + m <= lim:
                d = min(target, n - k)
                out[k:k + d] = True
                s += d
                k += d  # the step after a burst is clean: bursts stay distinct
                target = 0
                if k < n:
                    m = max(m, gamma * k - s)
                k += 1
                continue
            k += 1
        if not satisfies_assumption7(out, alpha, gamma):  # pragma: no cover - construction bug
            raise AssertionError("frequency-duration construction violated (3.8)")
        return out


@dataclass(frozen=True, kw_only=True)
class BernoulliSchedule(Schedule):
    """Each step jammed independently with probability ``p``."""

    KIND: ClassVar[str] = "bernoulli"
    p: float
    max_duration: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "p", _check_num(self.KIND, "p", self.p, 0.0, 1.0))
        if self.max_duration is not None:
            object.__setattr__(self, "max_duration", _check_int(self.KIND, "max_duration", self.max_duration, 1))

    @property
    def declared_bound(self) -> int | None:
        """The declared ``max_duration`` (a draw is checked against it), or None."""
        return self.max_duration

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.random(n) < self.p


KINDS: dict[str, type[Schedule]] = {
    c.KIND: c
    for c in (IntervalsSchedule, BoundedRandomSchedule, FrequencyDurationSchedule,
              BernoulliSchedule)
}

_REQUIRED = {
    "intervals": ("intervals",),
    "bounded-random": ("max_duration",),
    "frequency-duration": ("alpha", "gamma"),
    "bernoulli": ("p",),
}


def schedule_from_dict(d: Any, rule: int | None = None) -> Any:
    """Build a schedule from one ``[[attack.rules]]`` table, validating strictly.

    ``d`` holds ``kind`` plus that kind's keys and the common ``start``/``stop``.
    An ``edges`` key (the rule's selectors) is tolerated so a whole rule table
    can be passed; it must be a non-empty list of strings and is otherwise
    ignored here.  A deception kind (``fdi``, ``replay``, ``delay``) gives a
    :class:`Deception` instead, whose ``when`` is such a schedule.
    ``rule`` (1-based) only prefixes error messages:
    ``"attack rule 2: unknown key 'duraton' for kind 'intervals'"``.
    """
    pre = f"attack rule {rule}: " if rule is not None else ""
    if not isinstance(d, dict):
        raise ScheduleError(f"{pre}must be a table, got {type(d).__name__}")
    kinds = ", ".join(repr(k) for k in (*KINDS, *DECEPTION_KINDS))
    if "kind" not in d:
        raise ScheduleError(f"{pre}missing key 'kind' (one of {kinds})")
    kind = d["kind"]
    if isinstance(kind, str) and kind in DECEPTION_KINDS:
        return _deception_from_dict(d, pre)
    if not isinstance(kind, str) or kind not in KINDS:
        raise ScheduleError(f"{pre}unknown kind {_show(kind)} for key 'kind' (one of {kinds})")
    cls = KINDS[kind]
    allowed = {f.name for f in fields(cls)}
    for key in d:
        if key in ("kind", "edges"):
            continue
        if key not in allowed:
            raise ScheduleError(f"{pre}unknown key {_show(key)} for kind '{kind}' "
                                f"(allowed: {', '.join(sorted(allowed | {'edges'}))})")
    if "edges" in d:
        e = d["edges"]
        if not isinstance(e, list) or not e or not all(isinstance(x, str) for x in e):
            raise ScheduleError(f"{pre}key 'edges' must be a non-empty list of strings, "
                                f"got {_show(e)}")
    for key in _REQUIRED[kind]:
        if key not in d:
            raise ScheduleError(f"{pre}missing key '{key}' for kind '{kind}'")
    kwargs = {k: v for k, v in d.items() if k not in ("kind", "edges")}
    try:
        return cls(**kwargs)
    except ScheduleError as exc:
        raise ScheduleError(f"{pre}{exc}") from None


# ---------------------------------------------------------------------------
# deception actions (what the proxy does; the ``when`` schedule says at which steps)

#: The deception kinds of an ``[[attack.rules]]`` table.
DECEPTION_KINDS = ("fdi", "replay", "delay")
#: The values of an fdi rule's ``mode``.
FDI_MODES = ("bias", "scale", "random")


def _check_bool(kind: str, key: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise _fail(kind, key, "true or false", v)
    return bool(v)


@dataclass(frozen=True, kw_only=True)
class Deception:
    """Base of the deception actions: the timing schedule ``when`` of the rule.

    Parameters
    ----------
    when : Schedule
        The steps the action applies at (any timing kind; drawn per edge, seeded).
    """

    KIND: ClassVar[str] = ""
    when: Schedule

    def __post_init__(self) -> None:
        if not isinstance(self.when, Schedule):
            raise _fail(self.KIND, "when", "a timing table (kind = 'intervals', ...)", self.when)

    @property
    def kind(self) -> str:
        return self.KIND

    def jammed(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Boolean array of length ``steps``: True = the action applies at step k."""
        return self.when.jammed(steps, rng)

    @property
    def declared_bound(self) -> int | None:
        """The declared bound of the ``when`` schedule."""
        return self.when.declared_bound

    @property
    def bounded_by_construction(self) -> bool:
        """As the ``when`` schedule."""
        return self.when.bounded_by_construction

    def to_dict(self) -> dict[str, Any]:
        """Fully resolved table (``schedule_from_dict`` round-trips it)."""
        d: dict[str, Any] = {"kind": self.KIND}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                continue
            if isinstance(v, Schedule):
                v = v.to_dict()
            elif isinstance(v, tuple):
                v = list(v)
            d[f.name] = v
        return d


@dataclass(frozen=True, kw_only=True)
class FdiAction(Deception):
    """False-data injection: the proxy rewrites the packet's arrays (module docstring).

    Parameters
    ----------
    mode : str
        "bias" (``a + magnitude``), "scale" (``magnitude a``) or "random"
        (``a + U[-magnitude, magnitude]``).
    magnitude : float
        The bias, the factor, or the bound of the random perturbation (>= 0 for random).
    arrays : tuple of str or None
        Array names to change (None: all).
    components : tuple of int or None
        Indices into the last axis to change (None: all).
    compromised_key : bool
        The attacker holds the sender's key and re-signs the rewritten packet.
    """

    KIND: ClassVar[str] = "fdi"
    mode: str
    magnitude: float
    arrays: tuple[str, ...] | None = None
    components: tuple[int, ...] | None = None
    compromised_key: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        k = self.KIND
        if not isinstance(self.mode, str) or self.mode not in FDI_MODES:
            raise _fail(k, "mode", f"one of {', '.join(FDI_MODES)}", self.mode)
        lo = 0.0 if self.mode == "random" else -math.inf
        object.__setattr__(self, "magnitude", _check_num(k, "magnitude", self.magnitude, lo, math.inf))
        if self.arrays is not None:
            if (not isinstance(self.arrays, (list, tuple)) or not self.arrays
                    or not all(isinstance(a, str) and a for a in self.arrays)):
                raise _fail(k, "arrays", "a non-empty list of array names", self.arrays)
            object.__setattr__(self, "arrays", tuple(self.arrays))
        if self.components is not None:
            if (not isinstance(self.components, (list, tuple)) or not self.components
                    or not all(is_integer(c) and int(c) >= 0 for c in self.components)):
                raise _fail(k, "components", "a non-empty list of integers >= 0", self.components)
            object.__setattr__(self, "components", tuple(int(c) for c in self.components))
        object.__setattr__(self, "compromised_key", _check_bool(k, "compromised_key", self.compromised_key))

    def apply(self, a: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """The rewritten copy of one array ``a`` (``rng``: the per-step stream, random mode).

        Parameters
        ----------
        a : numpy.ndarray
            The array as sent.
        rng : numpy.random.Generator or None
            Required for mode "random".

        Returns
        -------
        numpy.ndarray
            A new float64 array of the same shape.
        """
        out = np.array(a, dtype=np.float64, copy=True)
        if out.ndim == 0 or out.size == 0:
            return out
        cols = [c for c in (self.components or range(out.shape[-1])) if c < out.shape[-1]]
        if not cols:
            return out
        view = out[..., cols]
        if self.mode == "bias":
            view = view + self.magnitude
        elif self.mode == "scale":
            view = view * self.magnitude
        else:
            if rng is None:
                raise ValueError("fdi mode 'random' needs a generator")
            view = view + rng.uniform(-self.magnitude, self.magnitude, size=view.shape)
        out[..., cols] = view
        return out


@dataclass(frozen=True, kw_only=True)
class ReplayAction(Deception):
    """Replay: the packet recorded ``delay_steps`` earlier on the edge replaces the fresh one.

    Parameters
    ----------
    delay_steps : int
        d >= 1.
    restamp : bool
        Rewrite the header's step and time to the fresh packet's.
    compromised_key : bool
        The attacker re-signs the restamped packet with the sender's key.
    """

    KIND: ClassVar[str] = "replay"
    delay_steps: int
    restamp: bool = False
    compromised_key: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        k = self.KIND
        object.__setattr__(self, "delay_steps", _check_int(k, "delay_steps", self.delay_steps, 1))
        object.__setattr__(self, "restamp", _check_bool(k, "restamp", self.restamp))
        object.__setattr__(self, "compromised_key", _check_bool(k, "compromised_key", self.compromised_key))


@dataclass(frozen=True, kw_only=True)
class DelayAction(Deception):
    """Delay: the proxy holds the packet ``delay_steps`` steps, then forwards its original bytes.

    Parameters
    ----------
    delay_steps : int
        d >= 1.
    """

    KIND: ClassVar[str] = "delay"
    delay_steps: int

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "delay_steps", _check_int(self.KIND, "delay_steps", self.delay_steps, 1))


DECEPTIONS: dict[str, type[Deception]] = {c.KIND: c for c in (FdiAction, ReplayAction, DelayAction)}

_DECEPTION_REQUIRED = {"fdi": ("when", "mode", "magnitude"), "replay": ("when", "delay_steps"),
                       "delay": ("when", "delay_steps")}


def _deception_from_dict(d: dict[str, Any], pre: str) -> Deception:
    kind = d["kind"]
    cls = DECEPTIONS[kind]
    allowed = {f.name for f in fields(cls)}
    for key in d:
        if key not in allowed and key not in ("kind", "edges"):
            raise ScheduleError(f"{pre}unknown key {_show(key)} for kind '{kind}' "
                                f"(allowed: {', '.join(sorted(allowed | {'edges'}))})")
    if "edges" in d:
        e = d["edges"]
        if not isinstance(e, list) or not e or not all(isinstance(x, str) for x in e):
            raise ScheduleError(f"{pre}key 'edges' must be a non-empty list of strings, got {_show(e)}")
    for key in _DECEPTION_REQUIRED[kind]:
        if key not in d:
            raise ScheduleError(f"{pre}missing key '{key}' for kind '{kind}'")
    when = d["when"]
    if not isinstance(when, dict):
        raise ScheduleError(f"{pre}key 'when' for kind '{kind}' must be a timing table "
                            f"(e.g. {{kind = 'intervals', intervals = [[50, 20]]}}), got {_show(when)}")
    if when.get("kind") in DECEPTION_KINDS or "edges" in when:
        raise ScheduleError(f"{pre}key 'when' for kind '{kind}' must be a timing table "
                            f"({', '.join(KINDS)}) without 'edges'")
    try:
        sched = schedule_from_dict(when)
    except ScheduleError as exc:
        raise ScheduleError(f"{pre}key 'when': {exc}") from None
    kwargs = {k: v for k, v in d.items() if k not in ("kind", "edges", "when")}
    try:
        return cls(when=sched, **kwargs)
    except ScheduleError as exc:
        raise ScheduleError(f"{pre}{exc}") from None
