"""events.jsonl: the run's event log, one JSON object per line, flushed as written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np


class EventLog:
    """events.jsonl: one JSON object per line, flushed as written so a crash loses nothing."""

    def __init__(self, path: Path) -> None:
        self._f = path.open("a", buffering=1)

    def write(self, kind: str, **fields: Any) -> None:
        self._f.write(json.dumps({"event": kind, **fields}, default=_json_default) + "\n")

    def close(self) -> None:
        self._f.close()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
