"""The run's append-only logs, flushed as written so a crash of the orchestrator loses nothing.

* ``events.jsonl`` (`EventLog`): one JSON object per line, what happened (readiness, steps,
  drops, the end of the run).
* ``steps.jsonl`` (`StepLog`): one JSON object per recorded step k, the very bodies the
  system's `Sink` recorded (every role's "phase_done" body and the channels dropped at k)
  and the receivers' verdict on every edge (`rrmpc.orchestrator.detection_metrics.LinkLog`).
  Feeding them back through a fresh sink (`read_steps`, ``rrmpc summarise``) rebuilds the
  recording of a run cut short, bit for bit: Python's JSON writes every float as its
  shortest exact representation.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

#: The file name of the per-step log in a run directory.
STEPS_FILE = "steps.jsonl"


class _JsonLines:
    """An append-only JSON-lines file, line-buffered so every complete line is on disk."""

    def __init__(self, path: Path) -> None:
        self._f = path.open("a", buffering=1)

    def _line(self, obj: dict[str, Any]) -> None:
        self._f.write(json.dumps(obj, default=_json_default) + "\n")

    def close(self) -> None:
        """Close the file."""
        self._f.close()


class EventLog(_JsonLines):
    """events.jsonl: one JSON object per line, flushed as written so a crash loses nothing.

    Parameters
    ----------
    path : Path
        The file, opened for appending.
    """

    def write(self, kind: str, **fields: Any) -> None:
        """Append one event ``{"event": kind, **fields}``."""
        self._line({"event": kind, **fields})


class StepLog(_JsonLines):
    """steps.jsonl: the per-step input of the `Sink`, one line per step, flushed per line.

    A line is ``{"k": k, "wall_s": s, "done": [[role, phase, body], ...], "dropped": [channel, ...]}``;
    ``wall_s`` is the time since the log was opened (diagnostic, never part of the recording).

    Parameters
    ----------
    path : Path
        The file, opened for appending.
    """

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self._t0 = time.monotonic()

    def write(self, k: int, done: dict[tuple[str, str], dict[str, Any]], dropped: set[str],
              links: dict[str, str] | None = None) -> None:
        """Append step k's phase reports, dropped channels and link outcomes (one ``write`` call per line)."""
        line = {"k": k, "wall_s": time.monotonic() - self._t0,
                "done": [[role, phase, body] for (role, phase), body in done.items()],
                "dropped": sorted(dropped), "links": dict(sorted((links or {}).items()))}
        self._line(line)


class LoggedStep(NamedTuple):
    """One line of a `StepLog`, as `StepLog.write` was given it."""

    k: int
    done: dict[tuple[str, str], dict[str, Any]]
    dropped: set[str]
    wall_s: float
    links: dict[str, str]


def read_steps(path: Path) -> Iterator[LoggedStep]:
    """The steps of a `StepLog`, in order, up to the last complete line.

    A torn last line (the writer killed mid-write) ends the log; so does a gap in k.

    Parameters
    ----------
    path : Path
        A ``steps.jsonl``.

    Yields
    ------
    LoggedStep
        ``(k, done, dropped, wall_s, links)`` as `StepLog.write` was given them.
    """
    expected = 0
    with path.open("r", encoding="utf-8", errors="replace") as f:
        for line in f:
            if not line.endswith("\n"):
                return  # torn write
            try:
                rec = json.loads(line)
                k = rec["k"]
                done = {(str(role), str(phase)): body for role, phase, body in rec["done"]}
                dropped = {str(c) for c in rec["dropped"]}
                wall_s = float(rec.get("wall_s", 0.0))
                links = {str(e): str(v) for e, v in rec.get("links", {}).items()}
            except (ValueError, KeyError, TypeError):
                return
            if k != expected:
                return
            expected += 1
            yield LoggedStep(k, done, dropped, wall_s, links)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, (bytes, bytearray)):
        return {"bytes_hex": bytes(o).hex()}
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
