"""The sections every scenario has: ``[scenario]`` (what to run), ``[realtime]``, ``[security]``,
``[detection]`` and ``[solver]``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rrmpc.scenario.checks import REQUIRED, Spec, choice, integer, number, text
from rrmpc.wire.errors import ConfigError

__all__ = [
    "CLOCKS",
    "SINE_DISTURBANCE",
    "scenario_spec",
    "REALTIME_SPEC",
    "RunConfig",
    "RealtimeConfig",
    "SECURITY_SPEC",
    "SecurityConfig",
    "DETECTION_SPEC",
    "DetectionConfig",
    "QP_SOLVERS",
    "SOLVER_PATHS",
    "SOLVER_SPEC",
    "SolverConfig",
]

#: The values of [scenario].clock.
CLOCKS = ("lockstep", "realtime")

#: A sinusoidal disturbance ``amplitude sin(omega t + phase)`` (units per system).
SINE_DISTURBANCE: Spec = {"amplitude": (number(0.0), 0.0), "omega": (number(), 0.0), "phase": (number(), 0.0)}


def scenario_spec(systems: tuple[str, ...]) -> Spec:
    """The keys of [scenario] when `systems` are the known values of ``system``."""
    return {
        "name": (text, "custom"),
        "description": (text, ""),
        "system": (choice(*systems), REQUIRED),
        "steps": (integer(1, 10_000_000), 600),
        "seed": (integer(0, 2**63 - 1), 1),
        "clock": (choice(*CLOCKS), "lockstep"),
        "method": (text, "proposed"),
    }


#: The keys of [realtime].
REALTIME_SPEC: Spec = {
    "deadline_fraction": (number(0.05, 1.0), 0.9),
    "startup_timeout_s": (number(1.0), 60.0),
    "phase_timeout_s": (number(0.1), 10.0),
    "send_margin_s": (number(0.0, 1.0), 0.005),
    "degraded_share": (number(0.0, 1.0), 0.05),
}


@dataclass(frozen=True)
class RunConfig:
    """The validated ``[scenario]`` table: what to run, how long, with which seed.

    Attributes
    ----------
    name : str
        Scenario name (run directories, figure titles).
    description : str
        One line for ``rrmpc scenarios``.
    system : str
        The controlled system (a key of the system registry, e.g. "auv", "fleet").
    steps : int
        Number of sampling steps k = 0 .. steps-1.
    seed : int
        Seed of every random draw of the run (attack plan streams).
    clock : str
        "lockstep" (phases as barriers) or "realtime" (wall-clock deadlines).
    method : str
        The control method, one of the system's methods.
    """

    name: str
    description: str
    system: str
    steps: int
    seed: int
    clock: str
    method: str

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> RunConfig:
        """From the validated [scenario] table."""
        return cls(**d)


@dataclass(frozen=True)
class RealtimeConfig:
    """The validated ``[realtime]`` table (used by the realtime clock only).

    Attributes
    ----------
    deadline_fraction : float
        Where in the sample period delta the realtime clock's deadline tick of step k
        falls: at (k + deadline_fraction) delta.
    startup_timeout_s : float
        Seconds the orchestrator waits for every role to be ready.
    phase_timeout_s : float
        Seconds one lockstep phase may stay open before the run ends naming the roles it
        waits on (a hung or stopped role); in the realtime clock, how long after step
        k+1's sense tick the plant's actuation report of step k may still be missing.
    send_margin_s : float
        The transport's share of a realtime deadline: a controller's sequence for step k
        must be sent by step k's actuation tick minus this margin (controller, attacker
        proxy, plant: two hops over the router), else it is not sent at all and the
        actuator's buffer covers the step.
    degraded_share : float
        A realtime run whose share of missed deadlines or of clock overruns exceeds this is
        marked ``realtime_degraded`` (one line on stderr, ``metrics.json``, comparison
        tables).
    """

    deadline_fraction: float
    startup_timeout_s: float
    phase_timeout_s: float = 10.0
    send_margin_s: float = 0.005
    degraded_share: float = 0.05

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> RealtimeConfig:
        """From the validated [realtime] table."""
        return cls(**d)


def boolean(key: str, v: Any) -> bool:
    """Checker of a true/false key."""
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: expected true or false, got {v!r:.40}")
    return v


#: The keys of [detection] (the controllers' model-based residual detector, agents.detector).
DETECTION_SPEC: Spec = {
    "residual": (boolean, False),
    "false_alarm_rate": (number(1e-12, 0.5, open_lo=True), 1e-3),
    "margin": (number(1.0), 2.0),
}


#: The keys of [security].
SECURITY_SPEC: Spec = {
    "insecure": (boolean, False),
    "tls": (boolean, True),
}


@dataclass(frozen=True)
class SecurityConfig:
    """The validated ``[security]`` table.

    Attributes
    ----------
    insecure : bool
        Run over open TCP without authentication or access control (debugging only; the
        orchestrator prints a warning). Default false: TLS with a per-run CA, a
        certificate per role, and the router's access control.
    tls : bool
        Authenticated transport (mutual TLS and the router's access control). ``false``
        keeps the packets' MACs but opens the router to plain TCP: for a network that is
        trusted or secured by other means, and for probing the MAC path from outside.
    """

    insecure: bool
    tls: bool = True

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> SecurityConfig:
        """From the validated [security] table."""
        return cls(**d)


@dataclass(frozen=True)
class DetectionConfig:
    """The validated ``[detection]`` table (default: off, so existing runs are unchanged).

    Attributes
    ----------
    residual : bool
        Every controller tests each received measurement against its one-step prediction
        (chi-square, `rrmpc.agents.detector`); a failing one is treated as lost.
    false_alarm_rate : float
        alpha: the threshold is chi^2_{d, 1-alpha}.
    margin : float
        Factor (>= 1) on the disturbance bounds the residual covariance is built from.
    """

    residual: bool
    false_alarm_rate: float
    margin: float

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> DetectionConfig:
        """From the validated [detection] table."""
        return cls(**d)


#: The values of [solver].path (`rrmpc.agents.solvers`).
SOLVER_PATHS = ("ipopt", "ipopt-compiled", "sqp", "sqp-compiled")
#: The values of [solver].qpsol: the SQP paths' QP solvers.
QP_SOLVERS = ("qrqp", "osqp", "piqp")


def _scale(key: str, v: Any) -> bool | str:
    """``"auto"`` (the path's default: on for sqp, off for the IPOPT paths) or a boolean."""
    if v == "auto" or isinstance(v, bool):
        return v
    raise ConfigError(f"{key}: expected \"auto\", true or false, got {type(v).__name__} {v!r}")


#: The keys of [solver].
SOLVER_SPEC: Spec = {
    "path": (choice(*SOLVER_PATHS), "ipopt"),
    "qpsol": (choice(*QP_SOLVERS), "qrqp"),
    "scale": (_scale, "auto"),
    "sqp_max_iter": (integer(1, 1000), 50),
    "rti_iterations": (integer(0, 100), 0),
    "rti_tol_pr": (number(0.0, open_lo=True), 1e-6),
    "compile_missing": (boolean, True),
}


@dataclass(frozen=True)
class SolverConfig:
    """The validated ``[solver]`` table: how every controller of the run solves its NLPs.

    The controllers' NLPs and results do not depend on it beyond the tolerances of
    docs/solvers.md: "ipopt" is the reference, "ipopt-compiled" gives the same iterates from
    generated C (bit-identical closed loops on the built-in scenarios), "sqp" the same local
    optimum within the stated tolerances, "sqp-compiled" the same as "sqp" from generated C.
    The dataclass's defaults are the common ones; a system may override them in its
    scenarios (the fleet's: "sqp" with "osqp", `SystemSchema.solver_defaults`).

    Attributes
    ----------
    path : {"ipopt", "ipopt-compiled", "sqp", "sqp-compiled"}
        The solver path (`rrmpc.agents.solvers.SolverSettings.path`).
    qpsol : {"qrqp", "osqp", "piqp"}
        The sparse QP solver of the SQP paths.
    scale : bool or None
        Solve the NLP in the controllers' declared scaled variables; None ("auto" in the
        TOML): the path's default, on for the SQP paths, off for the IPOPT paths.
    sqp_max_iter : int
        SQP iterations before an SQP path falls back to IPOPT.
    rti_iterations : int
        The real-time mode of the SQP paths: 0 (default) solves to convergence; K > 0
        accepts the K-th SQP iterate from the shifted warm start when it satisfies every
        constraint to ``rti_tol_pr``, else returns the exact SQP solve (IPOPT's where that
        fails too; docs/solvers.md).
    rti_tol_pr : float
        Largest constraint violation (scaled NLP) of an accepted real-time iterate.
    compile_missing : bool
        On a compiled path whose library is not in the cache yet: compile it when the
        controller is built (true), or solve on CasADi's own functions, with the same
        iterations, until ``rrmpc solvers build`` has compiled it (false).
    """

    path: str = "ipopt"
    qpsol: str = "qrqp"
    scale: bool | None = None
    sqp_max_iter: int = 50
    rti_iterations: int = 0
    rti_tol_pr: float = 1e-6
    compile_missing: bool = True

    @classmethod
    def from_section(cls, d: dict[str, Any]) -> SolverConfig:
        """From the validated [solver] table ("auto" scale is None)."""
        return cls(**{**d, "scale": None if d["scale"] == "auto" else d["scale"]})

    def to_json(self) -> dict[str, Any]:
        """The table as recorded in metrics.json (``scale`` "auto" when None)."""
        return {"path": self.path, "qpsol": self.qpsol, "scale": "auto" if self.scale is None else self.scale,
                "sqp_max_iter": self.sqp_max_iter, "rti_iterations": self.rti_iterations,
                "rti_tol_pr": self.rti_tol_pr, "compile_missing": self.compile_missing}
