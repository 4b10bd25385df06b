"""Schedules: semantics of each kind, step 0 clean, Assumption 7 checker, strict config."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rrmpc.scenario.schedules import (
    BernoulliSchedule,
    BoundedRandomSchedule,
    FrequencyDurationSchedule,
    IntervalsSchedule,
    run_lengths,
    satisfies_assumption7,
    schedule_from_dict,
)
from rrmpc.wire.errors import ScheduleError


def rng(seed=0):
    return np.random.default_rng(seed)


def brute_a7(jammed, alpha, gamma, tol=1e-7):
    """Exhaustive O(n^2) check of (3.8) over every window [k0, k1]."""
    a = np.asarray(jammed, dtype=np.int64)
    s = np.concatenate(([0], np.cumsum(a)))
    n = a.size
    for k0 in range(n):
        k1 = np.arange(k0, n)
        if np.any(s[k1 + 1] - s[k0] > alpha + gamma * (k1 - k0) + tol):
            return False
    return True


# -- intervals ---------------------------------------------------------------

def test_intervals_exact_and_merged():
    s = IntervalsSchedule(intervals=[[5, 3], [7, 4], [20, 1], [0, 2]])
    j = s.jammed(30, rng())
    expected = np.zeros(30, bool)
    expected[5:11] = True
    expected[20] = True
    expected[1] = True  # [0, 2] covers 0 and 1, but step 0 is never jammed
    assert np.array_equal(j, expected)
    assert run_lengths(j) == [(1, 1), (5, 6), (20, 1)]


def test_intervals_clipped_at_end_and_window():
    s = IntervalsSchedule(intervals=[[8, 10]])
    assert run_lengths(s.jammed(12, rng())) == [(8, 4)]
    w = IntervalsSchedule(intervals=[[2, 10]], start=4, stop=7)
    assert run_lengths(w.jammed(20, rng())) == [(4, 3)]
    assert not IntervalsSchedule(intervals=[]).jammed(10, rng()).any()
    assert IntervalsSchedule(intervals=[[1, 1]]).jammed(0, rng()).shape == (0,)


# -- bounded-random ----------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(max_d=st.integers(1, 12), min_gap=st.integers(1, 6), rate=st.floats(0.0, 1.0),
       seed=st.integers(0, 2**32 - 1), data=st.data())
def test_bounded_random_respects_assumption3(max_d, min_gap, rate, seed, data):
    min_d = data.draw(st.integers(1, max_d))
    s = BoundedRandomSchedule(max_duration=max_d, min_gap=min_gap, rate=rate, min_duration=min_d)
    steps = 500
    j = s.jammed(steps, rng(seed))
    assert not j[0]
    runs = run_lengths(j)
    for start, d in runs:
        assert d <= max_d
        if start + d < steps:  # not clipped by the end of the run
            assert d >= min_d
    for (s0, d0), (s1, _) in zip(runs, runs[1:]):
        assert s1 - (s0 + d0) >= min_gap


def test_bounded_random_rate_one_is_dense_and_gapped():
    s = BoundedRandomSchedule(max_duration=4, min_gap=2, rate=1.0, min_duration=4)
    j = s.jammed(25, rng())
    # launches at 1, 7, 13, 19 (4 jammed + 2 clean), the last clipped at 25
    assert run_lengths(j) == [(1, 4), (7, 4), (13, 4), (19, 4)]


# -- frequency-duration ------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(alpha=st.floats(0.0, 25.0), gamma=st.floats(0.01, 0.99),
       rate=st.floats(0.0, 1.0), seed=st.integers(0, 2**32 - 1), steps=st.integers(0, 300))
def test_frequency_duration_satisfies_3_8_every_window(alpha, gamma, rate, seed, steps):
    s = FrequencyDurationSchedule(alpha=alpha, gamma=gamma, rate=rate)
    j = s.jammed(steps, rng(seed))
    assert j.shape == (steps,)
    if steps:
        assert not j[0]
    assert brute_a7(j, alpha, gamma)
    assert satisfies_assumption7(j, alpha, gamma)
    runs = run_lengths(j)
    for _, d in runs:
        assert d <= s.longest_burst <= s.n_a
    for (s0, d0), (s1, _) in zip(runs, runs[1:]):
        assert s1 > s0 + d0  # distinct bursts


def test_frequency_duration_uses_budget_and_n_a():
    s = FrequencyDurationSchedule(alpha=5.0, gamma=0.5)
    assert s.n_a == 10  # ceil(5 / 0.5), Remark 3
    assert s.longest_burst == 9  # d <= 5 + 0.5 (d - 1)
    j = s.jammed(5000, rng(3))
    assert 0.4 < j.mean() <= 0.5 + 5 / 5000
    assert FrequencyDurationSchedule(alpha=3, gamma=0.25).n_a == 4
    assert FrequencyDurationSchedule(alpha=0.7, gamma=0.3).n_a == 1
    # alpha < 1 admits no jammed step at all
    assert not FrequencyDurationSchedule(alpha=0.9, gamma=0.5, rate=1.0).jammed(200, rng()).any()


def test_frequency_duration_caps_and_min_duration():
    s = FrequencyDurationSchedule(alpha=10, gamma=0.5, max_duration=3, rate=0.5)
    assert max(d for _, d in run_lengths(s.jammed(2000, rng(1)))) <= 3
    with pytest.raises(ScheduleError, match="min_duration"):
        FrequencyDurationSchedule(alpha=2, gamma=0.5, min_duration=5)


@settings(max_examples=150, deadline=None)
@given(bits=st.lists(st.booleans(), max_size=60), a4=st.integers(0, 24), g16=st.integers(1, 15))
def test_checker_matches_brute_force(bits, a4, g16):
    # dyadic alpha/gamma: every sum is exact in float, so both checks agree exactly
    j = np.array(bits, dtype=bool)
    alpha, gamma = a4 / 4, g16 / 16
    assert satisfies_assumption7(j, alpha, gamma) == brute_a7(j, alpha, gamma, tol=0.0)


def test_checker_known_cases():
    assert satisfies_assumption7(np.array([0, 1, 1, 1, 0], bool), 2.0, 0.5)  # 3 <= 2 + 0.5*2
    assert not satisfies_assumption7(np.array([0, 1, 1, 1, 1], bool), 2.0, 0.5)  # 4 > 3.5
    assert not satisfies_assumption7(np.array([1], bool), 0.5, 0.5)
    assert satisfies_assumption7(np.array([], bool), 0.0, 0.5)


# -- bernoulli ---------------------------------------------------------------

@pytest.mark.parametrize("p", [0.0, 0.1, 0.5, 1.0])
def test_bernoulli_rate(p):
    j = BernoulliSchedule(p=p).jammed(20000, rng(7))
    assert not j[0]
    assert abs(j[1:].mean() - p) < 0.015


# -- common ------------------------------------------------------------------

@pytest.mark.parametrize("sched", [
    IntervalsSchedule(intervals=[[0, 50]]),
    BoundedRandomSchedule(max_duration=5, rate=1.0),
    FrequencyDurationSchedule(alpha=5, gamma=0.5, rate=1.0),
    BernoulliSchedule(p=1.0),
])
def test_step0_clean_and_window(sched):
    for seed in range(5):
        j = sched.jammed(50, rng(seed))
        assert not j[0]
    w = type(sched)(**{**{k: v for k, v in sched.to_dict().items() if k != "kind"},
                       "start": 10, "stop": 20})
    j = w.jammed(50, rng(0))
    assert not j[:10].any() and not j[20:].any() and j[10:20].any()


def test_to_dict_round_trip():
    for s in [IntervalsSchedule(intervals=[[3, 2]], stop=9),
              BoundedRandomSchedule(max_duration=5, min_gap=2),
              FrequencyDurationSchedule(alpha=4, gamma=0.3, max_duration=2),
              BernoulliSchedule(p=0.2, start=3)]:
        assert schedule_from_dict(s.to_dict()) == s


# -- strict config -----------------------------------------------------------

@pytest.mark.parametrize("d, msg", [
    ({"kind": "intervals", "duraton": 3, "intervals": []},
     "attack rule 2: unknown key 'duraton' for kind 'intervals'"),
    ({"intervals": []}, "attack rule 2: missing key 'kind'"),
    ({"kind": "burst"}, "attack rule 2: unknown kind 'burst'"),
    ({"kind": "intervals"}, "attack rule 2: missing key 'intervals' for kind 'intervals'"),
    ({"kind": "intervals", "intervals": [[5]]}, "key 'intervals'"),
    ({"kind": "intervals", "intervals": [[5, 0]]}, "duration >= 1"),
    ({"kind": "intervals", "intervals": [[-1, 2]]}, "start >= 0"),
    ({"kind": "intervals", "intervals": [[1.0, 2]]}, "key 'intervals'"),
    ({"kind": "intervals", "intervals": [[True, 2]]}, "key 'intervals'"),
    ({"kind": "intervals", "intervals": "50,5"}, "key 'intervals'"),
    ({"kind": "bounded-random"}, "missing key 'max_duration'"),
    ({"kind": "bounded-random", "max_duration": 0}, "key 'max_duration'"),
    ({"kind": "bounded-random", "max_duration": True}, "key 'max_duration'"),
    ({"kind": "bounded-random", "max_duration": 3.0}, "key 'max_duration'"),
    ({"kind": "bounded-random", "max_duration": 3, "min_gap": 0}, "key 'min_gap'"),
    ({"kind": "bounded-random", "max_duration": 3, "rate": 1.5}, "key 'rate'"),
    ({"kind": "bounded-random", "max_duration": 3, "min_duration": 4}, "key 'min_duration'"),
    ({"kind": "frequency-duration", "alpha": 2}, "missing key 'gamma'"),
    ({"kind": "frequency-duration", "alpha": -1, "gamma": 0.5}, "key 'alpha'"),
    ({"kind": "frequency-duration", "alpha": 2, "gamma": 1.0}, "key 'gamma'"),
    ({"kind": "frequency-duration", "alpha": 2, "gamma": 0}, "key 'gamma'"),
    ({"kind": "frequency-duration", "alpha": float("nan"), "gamma": 0.5}, "key 'alpha'"),
    ({"kind": "frequency-duration", "alpha": "2", "gamma": 0.5}, "key 'alpha'"),
    ({"kind": "bernoulli", "p": 1.01}, "key 'p'"),
    ({"kind": "bernoulli", "p": False}, "key 'p'"),
    ({"kind": "bernoulli", "p": 0.1, "start": -1}, "key 'start'"),
    ({"kind": "bernoulli", "p": 0.1, "start": 5, "stop": 5}, "key 'stop'"),
    ({"kind": "bernoulli", "p": 0.1, "edges": []}, "key 'edges'"),
    ({"kind": "bernoulli", "p": 0.1, "edges": "auv/ca"}, "key 'edges'"),
])
def test_bad_config_messages(d, msg):
    with pytest.raises(ScheduleError) as exc:
        schedule_from_dict(d, rule=2)
    text = str(exc.value)
    assert msg in text
    assert text.startswith("attack rule 2: ")
    assert "\n" not in text


def test_not_a_table():
    with pytest.raises(ScheduleError, match="attack rule 1: must be a table"):
        schedule_from_dict(["intervals"], rule=1)


def test_from_dict_accepts_rule_table_and_toml_types():
    s = schedule_from_dict({"edges": ["auv/ca"], "kind": "intervals", "intervals": [[50, 5]]})
    assert s == IntervalsSchedule(intervals=((50, 5),))
    assert schedule_from_dict({"kind": "bernoulli", "p": 1}).p == 1.0
