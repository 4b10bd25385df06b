"""Every exception class of rrmpc, in one place.

The hierarchy is small and maps onto the command line's exit codes::

    RrmpcError                      base of every rrmpc error
    ├── ConfigError (ValueError)    bad input: scenario, CLI flags, configuration -> exit 2
    │   ├── ScheduleError           a bad attack rule (schedule keys)
    │   │   └── SelectorError       a bad edge selector of an attack rule
    │   ├── ZenohConfigError        a bad Zenoh configuration (file, mode, endpoint)
    │   ├── DesignError             bad input for the design command
    │   ├── SweepError              a bad sweep spec (keys, values, executor address)
    │   └── CliError                bad command-line input
    ├── PacketError (ValueError)    a packet failed validation (dropped and counted)
    └── RunError (RuntimeError)     a run that cannot go on -> exit 1
    Stop (BaseException)            control flow: ends a role loop cleanly (not an RrmpcError)

Every message is one line and names its cause (a key, a flag, a step). The standard
bases (``ValueError``, ``RuntimeError``) are kept so that code catching them still does.
This module imports nothing of rrmpc: every layer may import it.
"""

from __future__ import annotations

__all__ = [
    "RrmpcError",
    "ConfigError",
    "ScheduleError",
    "SelectorError",
    "ZenohConfigError",
    "DesignError",
    "SweepError",
    "CliError",
    "PacketError",
    "RunError",
    "Stop",
]


class RrmpcError(Exception):
    """Base class of every rrmpc error (never raised itself)."""


class ConfigError(RrmpcError, ValueError):
    """A one-line, specific configuration error (exit code 2 at the CLI).

    Raised for a bad scenario (unknown key, wrong type, out-of-range value), a bad
    command-line flag or a bad runtime configuration; the message names the key.
    """


class ScheduleError(ConfigError):
    """A bad attack configuration; the message is one line and names the key."""


class SelectorError(ScheduleError):
    """A malformed edge selector, or one that matches no edge of the scenario."""


class ZenohConfigError(ConfigError):
    """Bad Zenoh configuration (file, mode, endpoint); the message is one line."""


class DesignError(ConfigError):
    """Bad input for the design command (exit 2, one line)."""


class SweepError(ConfigError):
    """A bad sweep spec: unknown key path, bad value, unreachable executor (exit 2, one line)."""


class CliError(ConfigError):
    """Bad command-line input: exit code 2 with this one line."""


class PacketError(RrmpcError, ValueError):
    """A packet failed validation; ``reason`` is a short human line, ``code`` its category.

    ``code`` is stable and low-cardinality (used as a metrics key), ``reason``
    carries the specifics (step numbers, shapes) for the log line.

    Parameters
    ----------
    reason : str
        The one-line description (also the exception message).
    code : str, default "invalid"
        The category, e.g. ``"missing_field"``, ``"non_finite"``.
    """

    def __init__(self, reason: str, code: str = "invalid") -> None:
        super().__init__(reason)
        self.reason = reason
        self.code = code


class RunError(RrmpcError, RuntimeError):
    """A run that cannot go on; the message is one line and names the cause (exit 1)."""


class Stop(BaseException):
    """Raised inside a role loop to end it cleanly.

    Control flow (SIGINT/SIGTERM), so a `BaseException` as KeyboardInterrupt is: no
    ``except Exception`` on its way (a solver's guard against a failed solve, a handler's
    against a bad packet) may swallow it. As an `Exception`, a SIGTERM that came during a
    vehicle's solve was taken for a failed solve and the role ran on.
    """
