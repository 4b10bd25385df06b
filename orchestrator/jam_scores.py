"""Per-edge precision and recall of receiver-detected loss against the intended jam windows.

Step k's actuation deadline is ``t0 + (k + deadline_fraction) delta`` in wall time (``t0``:
the first step's tick). For every edge a jammed link carries, and every other edge of the run
(nothing intended there):

* intended: step k is intended on a jammed edge if its deadline falls in an ON window
  ``[on, off]`` (wall times of the jammer's changes);
* detected: the steps the edge's receiver recorded without a fresh packet (``<edge>_received``
  false) that the attack plan does not explain (``<edge>_jammed`` false); with no attack
  rule active, every missed step; less the steps whose sender reported it sent nothing
  (``unsent``: a realtime controller's own budget overrun, a measurement too late to solve or
  skipped as stale), which are no loss of the link: there was no packet to lose (counted as
  ``unsent``);
* matched with a tolerance of one step: an intended step k and a detected step j match if
  |j - k| <= 1, each step in at most one pair (greedy over the sorted steps, a maximum
  matching for this interval rule). The tolerance absorbs the step at each window edge
  whose packet left before the jam started (deadline inside, sent 0.9 delta earlier) or
  after it ended (lost, deadline just after ``off``). precision = matched / detected,
  recall = matched / intended; ``*_strict`` are the same without tolerance, |D & I| / |D|
  and |D & I| / |I|. None where the denominator is 0.

Used by the orchestrator (``metrics.json``'s ``network``, `rrmpc.orchestrator.netjam`) and
by ``experiments/jam_summary.py`` (the multi-run table of ``experiments/real_link_jamming.sh``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["edge_keys", "match_with_tolerance", "edge_scores", "clock_origin"]


def edge_keys(edge: str) -> tuple[str, str]:
    """The trajectory arrays of ``edge`` (``auv/ca`` -> ``ca_received``, ``ca_jammed``).

    Parameters
    ----------
    edge : str
        An attackable edge.

    Returns
    -------
    tuple of (str, str)
        The names of its receipt and its attack-plan arrays in ``trajectory.npz``.
    """
    short = edge.rsplit("/", 1)[-1]
    return f"{short}_received", f"{short}_jammed"


def match_with_tolerance(intended: Sequence[int], detected: Sequence[int], tol: int = 1) -> int:
    """Pairs (k, j), k intended and j detected, |j - k| <= tol, each step in one pair at most.

    Greedy: the earliest unused detected step within reach of each intended step in turn (a
    maximum matching when the pairs are intervals of one width).

    Parameters
    ----------
    intended : sequence of int
        The intended steps.
    detected : sequence of int
        The detected steps.
    tol : int
        The tolerance in steps.

    Returns
    -------
    int
        The number of pairs.
    """
    det = sorted(detected)
    i = pairs = 0
    for k in sorted(intended):
        while i < len(det) and det[i] < k - tol:
            i += 1
        if i < len(det) and det[i] <= k + tol:
            pairs += 1
            i += 1
    return pairs


def _ratio(a: int, b: int) -> float | None:
    return round(a / b, 4) if b else None


def edge_scores(tr: Mapping[str, Any], plan_edges: Sequence[str], jammed_edges: Sequence[str],
                windows: Sequence[tuple[float, float]], t0: float, delta: float, frac: float,
                unsent: Mapping[str, Collection[int]] | None = None) -> dict[str, dict]:
    """Per edge: the intended and detected steps, precision and recall (module docstring).

    Parameters
    ----------
    tr : mapping of str to array
        The recording's arrays (``trajectory.npz`` loaded, or the sink's arrays).
    plan_edges : sequence of str
        Every edge to score (edges without a receipt array are left out).
    jammed_edges : sequence of str
        The edges the jammed link carries.
    windows : sequence of (float, float)
        The ON windows, wall time (the same clock as ``t0``).
    t0 : float
        The first step's tick, wall time.
    delta : float
        The sample period (s).
    frac : float
        ``[realtime].deadline_fraction``.
    unsent : mapping of str to collection of int, or None
        Per edge, the steps its sender reported it sent nothing for (not losses).

    Returns
    -------
    dict of str to dict
        Per edge: ``jammed``, ``intended``, ``detected``, ``matched``, ``precision``,
        ``recall``, their ``*_strict`` forms, ``unsent`` (missed steps left out: nothing
        was sent), and the steps (``intended_steps``, ``detected_steps``).
    """
    out: dict[str, dict] = {}
    for edge in plan_edges:
        rec_key, jam_key = edge_keys(edge)
        if rec_key not in tr:
            continue  # this receiver records no per-step arrival
        received = np.asarray(tr[rec_key]).astype(bool)
        explained = np.asarray(tr[jam_key]).astype(bool) if jam_key in tr else np.zeros_like(received)
        n = len(received)
        deadline = t0 + (np.arange(n) + frac) * delta
        in_window = np.zeros(n, dtype=bool)
        if edge in jammed_edges:
            for on, off in windows:
                in_window |= (deadline >= on) & (deadline <= off)
        intended = [int(k) for k in np.flatnonzero(in_window)]
        missed = [int(k) for k in np.flatnonzero(~received & ~explained)]
        skip = set((unsent or {}).get(edge, ()))
        detected = [k for k in missed if k not in skip]
        matched = match_with_tolerance(intended, detected)
        strict = len(set(intended) & set(detected))
        out[edge] = {
            "jammed": edge in jammed_edges,
            "intended": len(intended), "detected": len(detected), "matched": matched,
            "precision": _ratio(matched, len(detected)), "recall": _ratio(matched, len(intended)),
            "precision_strict": _ratio(strict, len(detected)), "recall_strict": _ratio(strict, len(intended)),
            "unsent": len(missed) - len(detected), "intended_steps": intended, "detected_steps": detected,
        }
    return out


def clock_origin(samples: Sequence[tuple[float, int]], delta: float, frac: float) -> float | None:
    """Wall time t0 of the run's clock, estimated from samples of the recorded step count.

    At a sample (t, n) steps 0..n-1 were recorded, and step n-1 cannot be recorded before its
    actuation tick t0 + (n - 1 + frac) delta: so t0 <= t - (n - 1 + frac) delta, and the
    smallest bound is the estimate (late by the shortest record latency seen: a few ms with
    ~60 samples a run). The orchestrator knows t0 itself (``metrics.json``'s
    ``network.t0_epoch_s``); this is for recordings that do not.

    Parameters
    ----------
    samples : sequence of (float, int)
        (wall time, steps recorded by then), n >= 1.
    delta : float
        The sample period (s).
    frac : float
        ``[realtime].deadline_fraction``.

    Returns
    -------
    float or None
        The estimate; None without samples.
    """
    if not samples:
        return None
    return min(t - (n - 1 + frac) * delta for t, n in samples)
