"""IPOPT options shared by every controller's nlpsol: quiet, deterministic, warm-started.

Determinism: only iteration limits (never `max_cpu_time` or other wall-clock options),
MUMPS, no randomised strategies; the same inputs give bit-identical outputs in any process.
"""

from __future__ import annotations

from typing import Any


def ipopt_options(max_iter: int, tol: float, **extra: Any) -> dict[str, Any]:
    """nlpsol options; `extra` adds or overrides IPOPT ("ipopt.*") or CasADi keys."""
    return {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.linear_solver": "mumps",
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
        "error_on_fail": False,
        "verbose_init": False,
        # IPOPT trial points far outside the physical range can overflow a rollout; IPOPT
        # rejects them and backtracks. Do not print those evaluation warnings.
        "show_eval_warnings": False,
        **extra,
    }
