"""Progress of a long run on the terminal: one updating line on a TTY, a line per 10 % otherwise.

Two stages, both from the first second: the start-up (`Progress.startup`: roles ready i/N
while the role processes launch, join and build their nodes) and the steps
(`Progress.update`). The rate and the ETA of the steps are measured from the first step
recorded on, never from the start of the run (start-up is not a step), and the ETA reads
``eta --`` until `MEASURED_STEPS` steps have been timed.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

#: Steps timed (after the first one recorded) before an ETA is shown.
MEASURED_STEPS = 2

#: Off a TTY, the shortest interval between two start-up lines (s), besides the first and the last.
STARTUP_LINE_S = 2.0


class Progress:
    """A progress line of ``total`` units (steps, or sweep loops) on ``stream`` (stderr by default).

    Parameters
    ----------
    total : int
        Units to do.
    label : str
        The line's label.
    enabled : bool
        Print anything at all.
    stream : TextIO or None
        Where the line goes (default stderr).
    unit : str
        The unit's name on the line.
    """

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
        self._first: tuple[int, float] | None = None  # (units done, when) at the first update
        self._startup_shown: tuple[int, float] | None = None  # (ready, when) of the last start-up line

    def startup(self, ready: int, roles: int) -> None:
        """Show the start-up: ``ready`` of ``roles`` role processes ready so far.

        Parameters
        ----------
        ready : int
            Roles ready.
        roles : int
            Roles of the run.
        """
        if not self.enabled:
            return
        now = time.monotonic()
        last = self._startup_shown
        if last is not None:
            changed = ready != last[0]
            if self.tty and not changed and now - self._last_draw < 1.0:
                return  # a TTY line is redrawn when a role gets ready, and once a second for its clock
            if not self.tty and not (changed and ready == roles) and now - last[1] < STARTUP_LINE_S:
                return  # off a TTY: a line every STARTUP_LINE_S, and one when the last role is ready
        self._startup_shown = (ready, now)
        self._last_draw = now
        self._draw(f"{self.label}: start-up {now - self.t0:4.0f}s: roles ready {ready}/{roles}")

    def update(self, done: int, **fields: int | float) -> None:
        """Show ``done`` units of `total`, with ``fields`` (counters) at the end of the line."""
        if not self.enabled:
            return
        now = time.monotonic()
        if self._first is None:
            self._first = (done, now)
        decile = (10 * done) // self.total
        if self.tty and now - self._last_draw < 0.2 and done < self.total:
            return
        if not self.tty and decile == self._last_decile:
            return
        self._last_draw, self._last_decile = now, decile
        first_done, first_at = self._first
        timed = done - first_done
        if timed >= MEASURED_STEPS and now > first_at:
            rate = timed / (now - first_at)
            rate_text, eta_text = f"{rate:5.1f}", f"{(self.total - done) / rate:4.0f}s"
        else:
            rate_text, eta_text = "   --", "  --"
        extra = " ".join(f"{k}={v}" for k, v in fields.items())
        self._draw(f"{self.label}: {self.unit} {done}/{self.total} ({100 * done / self.total:3.0f}%) {rate_text} "
                   f"{self.unit}s/s eta {eta_text} {extra}")

    def _draw(self, line: str) -> None:
        if self.tty:
            self.stream.write("\r" + line[:150].ljust(100))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line (on a TTY)."""
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
