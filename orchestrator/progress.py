"""Progress of a long run on the terminal: one updating line on a TTY, a line per 10 % otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, total: int, label: str, *, enabled: bool = True, stream: TextIO | None = None,
                 unit: str = "step") -> None:
        self.total = max(1, total)
        self.label = label
        self.unit = unit
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.t0 = time.monotonic()
        self._last_draw = 0.0
        self._last_decile = -1

    def update(self, done: int, **fields: int | float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        decile = (10 * done) // self.total
        if self.tty and now - self._last_draw < 0.2 and done < self.total:
            return
        if not self.tty and decile == self._last_decile:
            return
        self._last_draw, self._last_decile = now, decile
        rate = done / max(now - self.t0, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        extra = " ".join(f"{k}={v}" for k, v in fields.items())
        line = (f"{self.label}: {self.unit} {done}/{self.total} ({100 * done / self.total:3.0f}%) {rate:5.1f} "
                f"{self.unit}s/s eta {eta:4.0f}s {extra}")
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(100))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
